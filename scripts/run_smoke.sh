#!/usr/bin/env bash
# Command 1 (main job) -- an END-TO-END SMOKE EVALUATION, not a benchmark result: the project ships no
# trained policy yet, so this saves a random-weight ACT checkpoint and runs the stock `lerobot-eval`
# with CARE on a real Meta-World env for one short episode, then prints the CARE telemetry.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh
export MUJOCO_GL="${MUJOCO_GL:-egl}" HF_HUB_OFFLINE=1 LEROBOT_CARE_MAX_EPISODE_STEPS="${STEPS:-40}"
OUT="${OUT:-outputs/smoke}"
rm -rf "$OUT"
.venv/bin/python -m lerobot_care.checkpoints "$OUT/ckpt" --env metaworld
.venv/bin/lerobot-eval --policy.path="$OUT/ckpt" --policy.device=cpu --policy.care.tau=1.5 \
  --env.type=metaworld --env.task=metaworld-push-v3 --eval.n_episodes=1 --eval.batch_size=1 \
  --output_dir="$OUT/eval"
.venv/bin/python - "$OUT/eval/eval_info.json" <<'PY'
import json, sys
info = json.load(open(sys.argv[1]))
for task in info["per_task"]:
    care = task["metrics"]["care"]
    print(f"[smoke] {task['task_group']}: success={task['metrics']['successes']}")
    print("[smoke] CARE:", {k: v for k, v in care.items() if k != "episodes"})
    for i, ep in enumerate(care["episodes"]):
        print(f"[smoke] episode {i}: {ep['n_inferences']} inferences, execution lengths {ep['execution_lengths']}")
PY
