#!/usr/bin/env bash
# Trains the project's small Diffusion Policy (the stochastic model that AAC needs) for one Meta-World
# task with the stock `lerobot-train`, resumably.
#   bash scripts/train_metaworld_diffusion.sh <task> [steps]        e.g.  button-press-topdown-v3 4000
# Demonstrations come from `lerobot-care-record-demos` (DEMOS=<root of the task's dataset>). Horizon 32
# (K = 32 actions from the observation on), so that H_max = min(15, floor(K/2)) = 15 as for the ACTs;
# DDIM with 10 inference steps, a 128-256-512 U-Net, no pretrained backbone (no download), group norm.
# Re-running the same command after an interruption resumes from the last checkpoint.
set -euo pipefail
cd "$(dirname "$0")/.."
TASK="${1:?task, e.g. button-press-topdown-v3}"
STEPS="${2:-4000}"
RUNS="${RUNS:-outputs/runs}"
DEMOS="${DEMOS:-$RUNS/demos/$TASK}"
OUT="${OUT:-$RUNS/train/diffusion_$TASK}"
export HF_HUB_OFFLINE=1 MUJOCO_GL="${MUJOCO_GL:-egl}"
ARGS=(
  --dataset.repo_id="local/metaworld_$TASK" --dataset.root="$DEMOS"
  --policy.type=diffusion --policy.device=cpu --policy.push_to_hub=false
  --policy.n_obs_steps="${N_OBS:-1}" --policy.horizon=32 --policy.n_action_steps=15 --policy.drop_n_last_frames=17
  --policy.down_dims='[128,256,512]' --policy.diffusion_step_embed_dim=64
  --policy.vision_backbone=resnet18 --policy.pretrained_backbone_weights=null --policy.use_group_norm=true
  --policy.crop_shape='[112,112]' --policy.noise_scheduler_type=DDIM --policy.num_inference_steps=10
  --policy.use_amp="${USE_AMP:-false}" --policy.optimizer_lr="${LR:-3e-4}"
  --batch_size="${BATCH:-8}" --steps="$STEPS" --save_freq="${SAVE_FREQ:-500}" --log_freq=100
  --num_workers="${WORKERS:-1}" --wandb.enable=false --seed=1
  --output_dir="$OUT" --job_name="diffusion_$TASK"
)
if [ -f "$OUT/checkpoints/last/pretrained_model/train_config.json" ]; then
  exec .venv/bin/lerobot-train --config_path="$OUT/checkpoints/last/pretrained_model/train_config.json" --resume=true --steps="$STEPS"
fi
exec .venv/bin/lerobot-train "${ARGS[@]}"
