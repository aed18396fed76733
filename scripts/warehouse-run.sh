#!/usr/bin/env bash
# The whole pipeline with every default on a warehouse-sized imported map (BENCHMARKS.md, "Plans: wall
# time and CPU"; docs/results/distillation-at-sites.md): a 50 × 30 m warehouse map no generator of this
# project made (scripts/warehouse-map.py), imported at 0.5 m cells (100 × 60 cells, 4,191 free, walls
# block views, 3 types, T 80, 60 candidate sensors), then `imas2 run --k 10 --budget paper`.
#
#   bash scripts/warehouse-run.sh [OUT] [SEED]      (release build first: cargo build --release -p imas2-cli)
#
# Prints the run's summary, then its wall time, CPU time and peak memory (needs GNU time, Debian's `time`).
# About an hour on two cores.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/warehouse-run}
seed=${2:-1}
imas2=${IMAS2:-target/release/imas2}
mkdir -p "$out"
python3 scripts/warehouse-map.py "$out/map" --width-m 50 --height-m 30 >/dev/null
"$imas2" scenario import ros-map "$out/map/map.yaml" --cell 0.5 --entry=-1.5,13.5 --goal north=20,25.5 --goal south=30.8,0.5 --goal east=45,15 \
  --sensors 60 --seed 1 >"$out/site.toml"
rm -rf "$out/run"
# GNU time (Debian package `time`) gives the wall, CPU and peak memory.
/usr/bin/time -f "wall %e s, CPU %U s user + %S s system, peak resident %M KB" \
  "$imas2" run --scenario "$out/site.toml" --k 10 --budget paper --seed "$seed" --out "$out/run"
