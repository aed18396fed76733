#!/usr/bin/env bash
# The whole pipeline with every default on an imported map no generator of this project made
# (BENCHMARKS.md, "Plans: wall time and CPU"; docs/results/distillation-at-sites.md), imported at 0.5 m
# cells with walls blocking views, 3 types, T 80, 60 candidate sensors:
#   warehouse  a 50 × 30 m warehouse (scripts/warehouse-map.py; 100 × 60 cells, 4,191 free), k 10;
#              about an hour on two cores
#   depot      a 30 × 15 m vehicle depot (scripts/depot-map.py; 60 × 30 cells, 1,415 free), k 3;
#              about half an hour on two cores
# then `imas2 run --k K --budget paper`.
#
#   bash scripts/site-run.sh SITE [OUT] [SEED]      (release build first: cargo build --release)
#
# Prints the run's summary, then its wall time, CPU time and peak memory (needs GNU time, Debian's `time`).
set -euo pipefail
cd "$(dirname "$0")/.."
site=${1:?usage: site-run.sh warehouse|depot [OUT] [SEED]}
out=${2:-out/$site-run}
seed=${3:-1}
imas2=${IMAS2:-target/release/imas2}
mkdir -p "$out"
case "$site" in
  warehouse)
    python3 scripts/warehouse-map.py "$out/map" --width-m 50 --height-m 30 >/dev/null
    place=(--entry=-1.5,13.5 --goal north=20,25.5 --goal south=30.8,0.5 --goal east=45,15)
    k=10 ;;
  depot)
    python3 scripts/depot-map.py "$out/map" >/dev/null
    place=(--entry=0.25,7.5 --goal workshop=27,7.5 --goal north=11,14.75 --goal south=20.75,0.25)
    k=3 ;;
  *) echo "site-run.sh: unknown site '$site' (warehouse or depot)" >&2; exit 2 ;;
esac
"$imas2" scenario import ros-map "$out/map/map.yaml" --cell 0.5 "${place[@]}" --sensors 60 --seed 1 >"$out/site.toml"
rm -rf "$out/run"
# GNU time (Debian package `time`) gives the wall, CPU and peak memory.
/usr/bin/time -f "wall %e s, CPU %U s user + %S s system, peak resident %M KB" \
  "$imas2" run --scenario "$out/site.toml" --k "$k" --budget paper --seed "$seed" --out "$out/run"
