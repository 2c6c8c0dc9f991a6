#!/usr/bin/env bash
# The project's Meta-World experiment for one task, resumable (re-run the same command to resume):
#   1. a clean-only H sweep ({5, 10, 15}, 20 episodes each) to pick the best clean fixed H;
#   2. the one-step perturbation protocol (configs/eval/ours/metaworld_act.yaml) for vanilla H=15,
#      vanilla at the best clean H (if it is not 15) and CARE (tau 1.5, gamma 0.85, cap 15, H_init 1).
#   bash scripts/run_metaworld_experiment.sh <task> <checkpoint dir> [extra sweep flags...]
set -euo pipefail
cd "$(dirname "$0")/.."
TASK="${1:?task, e.g. push-v3}"; CKPT="${2:?checkpoint dir}"; shift 2
OUT="${OUT:-results/metaworld_act}"
export MUJOCO_GL="${MUJOCO_GL:-egl}" HF_HUB_OFFLINE=1 OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
SWEEP=.venv/bin/lerobot-care-sweep
$SWEEP --config_path=configs/eval/ours/metaworld_act_hsweep.yaml --env.task="$TASK" --policy_path="$CKPT" \
  --output_dir="$OUT/hsweep/$TASK" "$@"
BEST=$(.venv/bin/python - "$OUT/hsweep/$TASK/rows.jsonl" <<'PY'
import sys
from lerobot_care.evaluation.records import read_jsonl
rows = read_jsonl(sys.argv[1])
sr = {int(m.removeprefix("fixed_h")): sum(r.success for r in rows if r.method == m) for m in {r.method for r in rows} if m.startswith("fixed_h")}
print(max(sorted(sr), key=lambda h: (sr[h], h)))  # ties go to the longer H (fewer inferences)
PY
)
echo "best clean H for $TASK: $BEST"
mkdir -p "$OUT/protocol/$TASK"
PROTO="$OUT/protocol/$TASK/protocol.yaml"  # the run's protocol file, kept next to its rows
{
  echo "include: $(realpath --relative-to="$OUT/protocol/$TASK" configs/eval/ours/metaworld_act.yaml)"
  echo "methods:"
  echo "  vanilla_h15: [--n_action_steps=15]"
  [ "$BEST" != 15 ] && echo "  vanilla_h$BEST: [--n_action_steps=$BEST]"
  echo "  care: [--n_action_steps=15, --care.tau=1.5, --care.gamma=0.85, --care.max_length=15, --care.init_length=1]"
} > "$PROTO"
$SWEEP --config_path="$PROTO" --env.task="$TASK" --policy_path="$CKPT" --output_dir="$OUT/protocol/$TASK" "$@"
