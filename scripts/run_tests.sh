#!/usr/bin/env bash
# Command 2: set up the machine, then run the test suite. With no arguments it runs everything but
# the `slow` tests (long sweeps and real training runs); `bash scripts/run_tests.sh -m slow` runs
# those, and any other arguments go to pytest as they are. CI runs both (.ci/run).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh
export MUJOCO_GL="${MUJOCO_GL:-egl}" HF_HUB_OFFLINE=1 TOKENIZERS_PARALLELISM=false
if [ "$#" -eq 0 ]; then
  set -- -m "not slow"
fi
exec .venv/bin/python -m pytest "$@"
