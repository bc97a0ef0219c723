#!/usr/bin/env bash
# The README's test command: build the environment if needed (idempotent), then run the whole suite offline.
# Extra arguments go to pytest (e.g. `bash scripts/test.sh tests/policy -k equivariance`).
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${HEP_VENV:-$PWD/.venv}"  # as in scripts/setup.sh
bash scripts/setup.sh
# Two pytest-xdist workers of one thread each fill two cores (one process with two threads leaves one idle through
# most of the suite: imports, model construction, subprocesses). --dist loadfile keeps a file's tests on one worker,
# so a module's fixtures (trained policies, recorded datasets) are built once. HEP_TEST_WORKERS=0 runs in-process.
export HF_HUB_OFFLINE=1 MUJOCO_GL="${MUJOCO_GL:-egl}" OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
set +e
"$VENV"/bin/python -m pytest -n "${HEP_TEST_WORKERS:-2}" --dist loadfile "${@:-tests}"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
  echo "pytest collected no tests: that is a failure" >&2
  exit 1
fi
exit "$rc"
