#!/usr/bin/env bash
# One scenario's policy-quality table (docs/results/policy-quality.md): the paper's training, the default
# training without its refinement pass (`--refine 0`) and the default (with it), each a 5-of-9 plan at the paper budget, then every
# plan's trained policies and the untrained baselines of its set on the same evaluation episodes, with the
# pooled reference (every sensor on all the set's observations, which no decentralised policy has) and the
# every-view bound (each sensor through all four views at once, which no policy of the set goes below).
#
#   scripts/policy-table.sh SCENARIO [SEED] [OUT]      e.g. scripts/policy-table.sh paper-det-small 1
#
# Prints a markdown table; the plans stay under OUT (default out/policy-table/SCENARIO-seedSEED).
# Takes about 10–20 minutes per scenario on a 2-core machine. Needs a release build
# (cargo build --release -p imas2-cli).
set -euo pipefail
scenario=${1:?usage: policy-table.sh SCENARIO [SEED] [OUT]}
seed=${2:-1}
out=${3:-out/policy-table/$scenario-seed$seed}
imas2=${IMAS2:-target/release/imas2}
eval_samples=8000
eval_seed=3
mkdir -p "$out"

plan() { # NAME ARGS...
    local name=$1
    shift
    local start
    start=$(date +%s)
    "$imas2" plan --scenario "$scenario" --k 5 --seed "$seed" --quiet --out "$out/$name" "$@" > "$out/$name.log"
    echo $(($(date +%s) - start)) > "$out/$name.wall"
    "$imas2" baseline static --plan "$out/$name" --eval-samples "$eval_samples" --seed "$eval_seed" > "$out/$name.cmp"
}

plan paper --training gradient --estimator paper --imitate-myopic 0
plan default --refine 0
plan refine

# A row of `baseline static`'s printout: "  NAME  H ± SE bits  ACC %  vs static D ± SE  vs myopic D ± SE".
field() { # FILE ROW -> "H|ACC|VS_STATIC|VS_MYOPIC"
    awk -v row="$2" '$1 == row || ($1 " " $2) == row {
        n = (($1 " " $2) == row) ? 1 : 0
        printf "%s|%s|%s %s %s|%s %s %s\n", $(2+n), $(6+n), $(10+n), $(11+n), $(12+n), $(15+n), $(16+n), $(17+n)
    }' "$1"
}
selected() { grep -o 'selected \[[0-9, ]*\]' "$1" | head -1 | sed 's/selected //'; }

echo "$scenario, 5 of 9, paper budget, seed $seed; $eval_samples evaluation episodes (seed $eval_seed), the same for every row."
echo
echo "| policies | set | H(Z\|Y) bits | accuracy | − best static of its set | − myopic of its set | plan wall |"
echo "|---|---|---|---|---|---|---|"
set_default=$(selected "$out/default.log")
for row in uniform cycle "best static" myopic lookahead pooled:lookahead every-view; do
    IFS='|' read -r h acc vs vm < <(field "$out/default.cmp" "$row")
    echo "| $row | $set_default | $h | $acc % | $vs | $vm | |"
done
for name in paper default refine; do
    case $name in
        paper) label="IMAS², the paper's training (\`--training gradient --estimator paper --imitate-myopic 0\`)" ;;
        default) label="IMAS², the default training without refinement (\`--refine 0\`)" ;;
        refine) label="IMAS², the default (one refinement pass)" ;;
    esac
    IFS='|' read -r h acc vs vm < <(field "$out/$name.cmp" trained)
    echo "| $label | $(selected "$out/$name.log") | $h | $acc % | $vs | $vm | $(cat "$out/$name.wall") s |"
done
