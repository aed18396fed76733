#!/usr/bin/env python3
"""Writes a vehicle depot's ROS map (map.yaml + map.pgm) that no scenario generator of this project made:
a hall with a vehicle door in the west wall, parked vans in two rows either side of a driving lane,
pillars along the lane, a workshop behind a partition in the east with a door and benches, doors in the
north and south walls, and patches of unknown space, as map_saver writes them.

    python3 scripts/depot-map.py OUT_DIR [--resolution 0.05] [--seed 1]

The hall is 30 x 15 m; the map frame's origin is the image's lower-left corner, at (0, 0) m, so the
vehicle door is at about (0.25, 7.5), the workshop at (27, 7.5), the north door at (11, 14.75) and the
south door at (20.75, 0.25).
"""
import argparse
import random

from rosmap import FREE, UNKNOWN, WALL, Canvas

p = argparse.ArgumentParser()
p.add_argument("out")
p.add_argument("--resolution", type=float, default=0.05)
p.add_argument("--seed", type=int, default=1)
a = p.parse_args()
rng = random.Random(a.seed)
width, height = 30.0, 15.0
canvas = Canvas(width, height, a.resolution)
box = canvas.box  # y from the top edge: the map frame's y is height - y

t = 0.3  # wall thickness, m
box(0, 0, width, t, WALL)
box(0, height - t, width, height, WALL)
box(0, 0, t, height, WALL)
box(width - t, 0, width, height, WALL)
box(0, 6.0, t, 9.0, FREE)  # vehicle door, west
box(10.0, 0, 12.0, t, FREE)  # north door
box(20.0, height - t, 21.5, height, FREE)  # south door
# Parked vans, 2 m wide and 3 m long, nose to the wall, a metre apart, on both sides of the lane.
for x in (4.0, 7.0, 13.0, 16.0):
    box(x, 1.0, x + 2.0, 4.0, WALL)
for x in (4.0, 7.0, 13.0):
    box(x, 11.0, x + 2.0, 14.0, WALL)
# Pillars along the driving lane, 0.5 m square.
for x in (6.5, 12.5, 18.5):
    box(x, 5.5, x + 0.5, 6.0, WALL)
    box(x, 9.0, x + 0.5, 9.5, WALL)
# The workshop: a partition at x 23 with a door, two benches inside.
box(23.0, 0, 23.3, height, WALL)
box(23.0, 6.5, 23.3, 8.5, FREE)
box(25.5, 1.0, 28.5, 2.0, WALL)
box(25.5, 13.0, 28.5, 14.0, WALL)
# Unknown patches where the scan did not reach.
for _ in range(4):
    ux, uy = rng.uniform(2, width - 4), rng.uniform(1, height - 2)
    box(ux, uy, ux + rng.uniform(0.3, 0.8), uy + rng.uniform(0.3, 0.8), UNKNOWN)
canvas.write(a.out, "depot-map.py", ("0.0", "0.0"))
print(f"{a.out}/map.yaml: {canvas.W}x{canvas.H} pixels of {a.resolution} m")
