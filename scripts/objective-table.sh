#!/usr/bin/env bash
# The default plan's trained policies against the untrained baselines of their own set, for one
# objective, on the paper's four worlds at 5 of 9 (docs/results/policy-quality.md): each plan with the
# default training, then `baseline static --plan` (the plan's objective) on fresh episodes, every row
# of a world on the same episodes. Prints a markdown table of each row's value and its paired
# difference to the trained policies.
#
#   scripts/objective-table.sh [OBJECTIVE] [SEED] [EVAL_SAMPLES] [SCENARIO...]
#       e.g. scripts/objective-table.sh trajectory 1 20000
#
# Plans stay under out/objective-table/OBJECTIVE-seedSEED/SCENARIO; a plan already there is resumed
# (`plan --resume`: quick when finished, refused naming the setting when it was made with other
# defaults than today's; remove its directory and its .json to plan it again).
# Needs a release build (cargo build --release -p imas2-cli); about 5–15 minutes per world on two cores.
set -euo pipefail
cd "$(dirname "$0")/.."
objective=${1:-trajectory}
seed=${2:-1}
eval_samples=${3:-20000}
shift $(($# < 3 ? $# : 3))
scenarios=("$@")
[ ${#scenarios[@]} -gt 0 ] || scenarios=(paper-stoch-large paper-det-small paper-stoch-small paper-det-large)
imas2=${IMAS2:-target/release/imas2}
eval_seed=6
out=out/objective-table/$objective-seed$seed
mkdir -p "$out"

for s in "${scenarios[@]}"; do
  if [ -f "$out/$s/plan.json" ]; then
    "$imas2" plan --scenario "$s" --k 5 --objective "$objective" --seed "$seed" --quiet --resume --out "$out/$s" > /dev/null
  else
    start=$(date +%s)
    "$imas2" plan --scenario "$s" --k 5 --objective "$objective" --seed "$seed" --quiet --out "$out/$s" > "$out/$s.log"
    echo $(($(date +%s) - start)) > "$out/$s.wall"
  fi
  [ -f "$out/$s.json" ] || "$imas2" baseline static --plan "$out/$s" --eval-samples "$eval_samples" --seed "$eval_seed" --json > "$out/$s.json"
done

python3 - "$objective" "$out" "$eval_samples" "${scenarios[@]}" <<'EOF'
import json, sys
objective, out, samples, scenarios = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4:]
rows = ["best static", "myopic", "lookahead", "pooled:lookahead", "every-view"]
label = {"type": "H(Z\\|Y)", "trajectory": "H(X_e\\|Y)"}[objective]
print(f"{objective} objective ({label}, bits), 5 of 9, default training, seed of the plans {out.rsplit('seed', 1)[1]};")
print(f"{samples} fresh episodes per world (seed 6), every row of a world on the same episodes; "
      "each cell is the row's value, then the row minus the trained policies, paired (± one s.e.; positive: trained better).")
print()
print("| world | selected | trained | " + " | ".join(rows) + " |")
print("|---|---|---|" + "---|" * len(rows))
for s in scenarios:
    r = json.load(open(f"{out}/{s}.json"))
    by = {row["policy"]: row for row in r["rows"]}
    t = by["trained"]
    cells = []
    for name in rows:
        row = by[name]
        d, se = row["minus_trained_bits"], row["minus_trained_std_error"]
        cells.append(f"{row['entropy_bits']:.4f} ({d:+.4f} ± {se:.4f}, {d / se:+.1f} s.e.)")
    plan = json.load(open(f"{out}/{s}/plan.json"))
    print(f"| {s} | {plan['selected']} | {t['entropy_bits']:.4f} | " + " | ".join(cells) + " |")
EOF
