#!/usr/bin/env bash
# Trains the project's small ACT for one Meta-World task with the stock `lerobot-train`, resumably.
#   bash scripts/train_metaworld_act.sh <task> [steps]        e.g.  push-v3 6000
# Demonstrations come from `lerobot-care-record-demos` (DEMOS=<root of the task's dataset>).
# Re-running the same command after an interruption resumes from the last checkpoint.
set -euo pipefail
cd "$(dirname "$0")/.."
TASK="${1:?task, e.g. push-v3}"
STEPS="${2:-6000}"
RUNS="${RUNS:-outputs/runs}"
DEMOS="${DEMOS:-$RUNS/demos/$TASK}"
OUT="${OUT:-$RUNS/train/act_$TASK}"
export HF_HUB_OFFLINE=1 MUJOCO_GL="${MUJOCO_GL:-egl}"
ARGS=(
  --dataset.repo_id="local/metaworld_$TASK" --dataset.root="$DEMOS"
  --policy.type=act --policy.device=cpu --policy.push_to_hub=false
  --policy.chunk_size=30 --policy.n_action_steps=15
  --policy.dim_model=256 --policy.n_heads=8 --policy.dim_feedforward=1024
  --policy.n_encoder_layers=2 --policy.n_decoder_layers=1 --policy.use_vae=false
  --policy.vision_backbone=resnet18 --policy.pretrained_backbone_weights=null
  --policy.use_amp="${USE_AMP:-true}" --policy.optimizer_lr="${LR:-1e-4}" --policy.optimizer_lr_backbone="${LR:-1e-4}"
  --batch_size="${BATCH:-8}" --steps="$STEPS" --save_freq="${SAVE_FREQ:-500}" --log_freq=100
  --num_workers="${WORKERS:-1}" --wandb.enable=false --seed=1
  --output_dir="$OUT" --job_name="act_$TASK"
)
if [ -f "$OUT/checkpoints/last/pretrained_model/train_config.json" ]; then
  exec .venv/bin/lerobot-train --config_path="$OUT/checkpoints/last/pretrained_model/train_config.json" --resume=true --steps="$STEPS"
fi
exec .venv/bin/lerobot-train "${ARGS[@]}"
