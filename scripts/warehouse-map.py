#!/usr/bin/env python3
"""Writes a warehouse-like ROS map (map.yaml + map.pgm) that no scenario generator of this project made:
racks of shelving in long rows with aisles, cross aisles, pillars, a loading dock on the west wall, an
office block and patches of unknown space, as map_saver writes them (free 254, occupied 0, unknown 205).

    python3 scripts/warehouse-map.py OUT_DIR [--width-m 50] [--height-m 30] [--resolution 0.05] [--seed 1]

The map frame's origin is the image's lower-left corner, at (-2.0, -1.5) m.
"""
import argparse
import random

from rosmap import FREE, UNKNOWN, WALL, Canvas

p = argparse.ArgumentParser()
p.add_argument("out")
p.add_argument("--width-m", type=float, default=50.0)
p.add_argument("--height-m", type=float, default=30.0)
p.add_argument("--resolution", type=float, default=0.05)
p.add_argument("--seed", type=int, default=1)
a = p.parse_args()
rng = random.Random(a.seed)
canvas = Canvas(a.width_m, a.height_m, a.resolution)
box = canvas.box

t = 0.3  # wall thickness, m
box(0, 0, a.width_m, t, WALL)
box(0, a.height_m - t, a.width_m, a.height_m, WALL)
box(0, 0, t, a.height_m, WALL)
box(a.width_m - t, 0, a.width_m, a.height_m, WALL)
# Loading dock: an opening in the west wall, the robot's entry.
box(0, a.height_m * 0.4, t, a.height_m * 0.6, FREE)
# Racks: rows running north-south, 1.2 m deep, aisles of 2.4 m, a cross aisle every 9 m.
x = 6.0
while x + 1.2 < a.width_m - 6.0:
    y = 2.0
    while y < a.height_m - 2.0:
        length = min(9.0 - 2.0, a.height_m - 2.0 - y)
        box(x, y, x + 1.2, y + length, WALL)
        y += 9.0
    x += 1.2 + 2.4
# Pillars along the dock zone, 0.6 m square.
for y in (5.0, 12.0, 19.0, 26.0):
    if y < a.height_m - 1:
        box(3.0, y, 3.6, y + 0.6, WALL)
# An office block in the north-east corner with a door.
ox, oy = a.width_m - 6.0, 0
box(ox, oy, ox + 0.3, oy + 6.0, WALL)
box(ox, oy + 6.0, a.width_m, oy + 6.3, WALL)
box(ox, oy + 2.0, ox + 0.3, oy + 3.0, FREE)
# Unknown patches where the scan did not reach, and noise on the racks' faces.
for _ in range(6):
    ux, uy = rng.uniform(5, a.width_m - 8), rng.uniform(2, a.height_m - 4)
    box(ux, uy, ux + rng.uniform(0.3, 1.0), uy + rng.uniform(0.3, 1.0), UNKNOWN)
canvas.write(a.out, "warehouse-map.py", ("-2.0", "-1.5"))
print(f"{a.out}/map.yaml: {canvas.W}x{canvas.H} pixels of {a.resolution} m")
