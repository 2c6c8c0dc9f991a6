#!/usr/bin/env bash
# Command 1 (main job): set up the machine, then a REDUCED one-step perturbation comparison, Vanilla vs
# CARE, with the embedded ACT on real Meta-World push-v3 (lerobot-care-demo). No download.
set -euo pipefail
cd "$(dirname "$0")/.."
echo "[setup] installing (first run: about 4 minutes; afterwards a no-op) ..."
bash scripts/install.sh > outputs.install.log 2>&1 || { tail -30 outputs.install.log; exit 1; }
echo "[setup] ready: $(tail -1 outputs.install.log)"
export MUJOCO_GL="${MUJOCO_GL:-egl}" HF_HUB_OFFLINE=1 OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}" PYTHONWARNINGS=ignore
exec .venv/bin/lerobot-care-demo "$@"
