#!/usr/bin/env bash
# The README's main job: build the environment if needed, then generate simulated demos, train HEP's CPU preset,
# evaluate it with lerobot-eval and print the success rate. Arguments go to `python -m lerobot_hep.quickstart`
# (e.g. --task pick_lift --episodes 50 --steps 3000; --help lists them).
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${HEP_VENV:-$PWD/.venv}"  # as in scripts/setup.sh
bash scripts/setup.sh
export HF_HUB_OFFLINE=1 MUJOCO_GL="${MUJOCO_GL:-egl}" OMP_NUM_THREADS="${OMP_NUM_THREADS:-2}"
exec "$VENV"/bin/python -m lerobot_hep.quickstart "$@"
