#!/usr/bin/env bash
# The README's test command: build the environment if needed (idempotent), then run the whole suite offline.
# Extra arguments go to pytest (e.g. `bash scripts/test.sh tests/policy -k equivariance`).
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${HEP_VENV:-$PWD/.venv}"  # as in scripts/setup.sh
bash scripts/setup.sh
export HF_HUB_OFFLINE=1 MUJOCO_GL="${MUJOCO_GL:-egl}" OMP_NUM_THREADS="${OMP_NUM_THREADS:-2}"
set +e
"$VENV"/bin/python -m pytest "${@:-tests}"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
  echo "pytest collected no tests: that is a failure" >&2
  exit 1
fi
exit "$rc"
