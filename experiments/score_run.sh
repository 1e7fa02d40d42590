#!/usr/bin/env bash
# Score a long training run by the rule the shipped fast weights were chosen by: the uniform average
# of its validation checkpoints of steps 6,000-10,000, tracked on val under TRE with 4 segments,
# paired per video against a baseline's results.
#
#   bash experiments/score_run.sh RUN_DIR [VAL_DATASET] [OUT_DIR] [BASELINE_RESULTS] [TRACKER_SETTINGS]
#
# RUN_DIR is a `siamevent train --out` folder run with train.keep_val_checkpoints=true and
# --val-every 1000. Defaults (inside the repository's git-ignored out/): VAL_DATASET out/val_sim,
# OUT_DIR out/tre4, BASELINE_RESULTS out/tre4/baseline/results.json, made with the shipped weights by
# `python experiments/tracker_variants.py --dataset out/val_sim --out out/tre4 --workers 2
# --protocol tre --segments 4 '{"baseline":{}}'`. The average is written to
# ${SOUP_DIR:-out/soup}/NAME_6to10.pt, NAME being RUN_DIR's last component. TRACKER_SETTINGS
# are tracker settings the run validated with (its --val-tracker-set), as JSON object members:
# '"motion_compensation": true'. STEPS (environment) names other checkpoints to average, e.g. a run
# at batch 16 that sees the same pairs by step 5,000: STEPS="3000 3500 4000 4500 5000" (the
# average is then NAME_3000to5000.pt).
set -euo pipefail
if [ $# -lt 1 ]; then
    echo "usage: bash experiments/score_run.sh RUN_DIR [VAL_DATASET] [OUT_DIR] [BASELINE_RESULTS] [TRACKER_SETTINGS]" >&2
    exit 2
fi
RUN_DIR=${1%/}
VAL=${2:-out/val_sim}
OUT=${3:-out/tre4}
BASELINE=${4:-out/tre4/baseline/results.json}
SETTINGS=${5:+, $5}
if [ -n "${STEPS:-}" ]; then
    read -r -a STEP_LIST <<< "$STEPS"
    NAME=$(basename "$RUN_DIR")_${STEP_LIST[0]}to${STEP_LIST[-1]}
else
    STEP_LIST=(6000 7000 8000 9000 10000)
    NAME=$(basename "$RUN_DIR")_6to10
fi
CHECKPOINTS=()
for step in "${STEP_LIST[@]}"; do
    path=$(printf '%s/val/step_%07d.pt' "$RUN_DIR" "$step")
    if [ ! -f "$path" ]; then
        echo "score_run: $path is missing (the run must reach step ${STEP_LIST[-1]} with keep_val_checkpoints)" >&2
        exit 1
    fi
    CHECKPOINTS+=("$path")
done
if [ ! -f "$BASELINE" ]; then
    echo "score_run: baseline $BASELINE is missing (see the command in this script's header)" >&2
    exit 1
fi
HERE=$(cd "$(dirname "$0")" && pwd)
SOUP=${SOUP_DIR:-out/soup}/$NAME.pt
mkdir -p "$(dirname "$SOUP")"
python "$HERE/average_weights.py" --out "$SOUP" "${CHECKPOINTS[@]}"
python "$HERE/tracker_variants.py" --dataset "$VAL" --out "$OUT" --workers 2 --protocol tre --segments 4 \
    "{\"$NAME\":{\"weights\":\"$SOUP\"$SETTINGS}}" 2>&1 | tail -1
siamevent compare "$OUT/$NAME/results.json" "$BASELINE"
siamevent compare --ope "$OUT/$NAME/results.json" "$BASELINE" | tail -1
