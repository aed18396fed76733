#!/usr/bin/env bash
# Training time per policy-gradient iteration on imported warehouse maps (scripts/warehouse-map.py) against
# the paper's world, one thread, the same command for each, rounds alternating. Prints a markdown table.
#   bash scripts/site-iterations.sh [ROUNDS]      (release build of imas2 first: cargo build --release -p imas2-cli)
set -euo pipefail
cd "$(dirname "$0")/.."
rounds=${1:-5}
imas2=target/release/imas2
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
python3 scripts/warehouse-map.py "$work/w100" --width-m 50 --height-m 50 >/dev/null
python3 scripts/warehouse-map.py "$work/w40" --width-m 20 --height-m 20 >/dev/null
"$imas2" scenario import ros-map "$work/w100/map.yaml" --cell 0.5 --entry=-1.5,23 --goal north=20,45 --goal south=30.8,0.5 --goal east=45,30 --sensors 60 --seed 1 >"$work/w100.toml" 2>/dev/null
"$imas2" scenario import ros-map "$work/w40/map.yaml" --cell 0.5 --entry=-1.5,8.5 --goal north=9,16 --goal south=12.8,0.5 --goal east=15.5,16 --sensors 30 --horizon 40 --seed 1 >"$work/w40.toml" 2>/dev/null
declare -A times
for r in $(seq "$rounds"); do
  for s in paper-stoch-large "$work/w100.toml" "$work/w40.toml"; do
    rm -rf "$work/plan"
    ms=$("$imas2" plan --scenario "$s" --candidates 0,1,2,3,4 --k 1 --iterations 30 --samples 100 --imitate-myopic 0 --eval-samples 100 \
      --threads 1 --estimator stepwise --seed 1 --out "$work/plan" --quiet | grep -oE '[0-9.]+ ms per iteration' | cut -d' ' -f1)
    times[$s]="${times[$s]:-} $ms"
  done
done
median() { tr ' ' '\n' <<<"$1" | grep . | sort -g | awk '{a[NR]=$1} END {print (NR % 2) ? a[(NR+1)/2] : (a[NR/2] + a[NR/2+1]) / 2}'; }
paper=$(median "${times[paper-stoch-large]}")
echo "| world | cells, free | T | ms per iteration (median of $rounds) | × paper |"
echo "|---|---|---|---|---|"
echo "| paper-stoch-large | 10×10 | 15 | $paper | 1 |"
for s in w100 w40; do
  m=$(median "${times[$work/$s.toml]}")
  free=$(python3 -c "import re,sys; t=open('$work/$s.toml').read(); w=int(re.search(r'width = (\d+)',t).group(1)); h=int(re.search(r'height = (\d+)',t).group(1)); o=t.count('], [')+1; print(f'{w}×{h}, {w*h-o}')")
  horizon=$(grep -m1 '^horizon' "$work/$s.toml" | grep -oE '[0-9]+')
  echo "| warehouse import $s | $free | $horizon | $m | $(python3 -c "print(round($m/$paper, 1))") |"
done
