#!/usr/bin/env bash
# The growth table: one policy-gradient iteration's cost and the peak memory of a short plan, on generated
# buildings of side 10, 20, 40, 100 and 200 cells and horizons 15, 40, 80 and 150 (3 robot types).
#
#   bash scripts/growth-table.sh [--sides "10 20 40"] [--horizons "15 40"] [--iterations 5] [--estimator E] > table.md
#
# Each cell: `imas2 plan --candidates 0 --k 1 --iterations I --samples 100 --imitate-myopic 0 --threads 1` on
# `imas2 scenario generate building --size SxS --sensors 8 --types 3 --horizon T --seed 1` (with
# `--estimator E` when given, else the plan's default); ms is the plan's
# median time per iteration (`ms_per_iteration`), memory the process's peak resident set (GNU time's %M),
# which holds the I·100 training episodes, not a full plan's N·M. Release build of imas2 first.
# IMAS2=path/to/imas2 runs another build (to compare two).
set -euo pipefail
cd "$(dirname "$0")/.."
sides="10 20 40 100 200"
horizons="15 40 80 150"
iterations=5
estimator=()
while [ $# -gt 0 ]; do
  case "$1" in
    --sides) sides="$2"; shift 2 ;;
    --horizons) horizons="$2"; shift 2 ;;
    --iterations) iterations="$2"; shift 2 ;;
    --estimator) estimator=(--estimator "$2"); shift 2 ;;
    *) echo "usage: bash scripts/growth-table.sh [--sides \"10 20\"] [--horizons \"15 40\"] [--iterations 5] [--estimator E]" >&2; exit 2 ;;
  esac
done
imas2=${IMAS2:-target/release/imas2}
[ -x "$imas2" ] || { echo "growth-table: build first: cargo build --release -p imas2-cli" >&2; exit 1; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
header="| grid |"
rule="|---|"
for t in $horizons; do header="$header T $t: ms / MB |"; rule="$rule---|"; done
echo "$header"
echo "$rule"
for s in $sides; do
  row="| ${s}×${s} |"
  for t in $horizons; do
    scenario="$work/site-$s-$t.toml"
    "$imas2" scenario generate building --size "${s}x${s}" --sensors 8 --types 3 --horizon "$t" --seed 1 > "$scenario"
    out="$work/plan-$s-$t"
    /usr/bin/time -f "%M" -o "$work/rss" "$imas2" plan --scenario "$scenario" --candidates 0 --k 1 --iterations "$iterations" \
      --samples 100 --imitate-myopic 0 --eval-samples 100 --threads 1 "${estimator[@]}" --quiet --out "$out" > /dev/null
    ms=$(python3 -c "import json,sys; print(f\"{json.load(open(sys.argv[1]))['ms_per_iteration']:.1f}\")" "$out/plan.json")
    mb=$(( $(tail -1 "$work/rss") / 1024 ))
    row="$row $ms / $mb |"
  done
  echo "$row"
done
