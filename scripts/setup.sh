#!/usr/bin/env bash
# Build the project's environment from nothing: system libraries, a Python 3.12 venv, torch, escnn (over a
# lie_learn rebuilt for numpy 2) and this package with its sim/viz/test/metaworld extras. Idempotent: a second run only
# checks a stamp and returns in seconds.
#   HEP_VENV   where the venv goes (default: .venv in the repository)
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${HEP_VENV:-$PWD/.venv}"

# --- system packages: FFmpeg 5 libraries for torchcodec video decoding, Mesa EGL for headless MuJoCo --------------
APT_PKGS="libavutil57 libavcodec59 libavformat59 libavdevice59 libavfilter8 libswscale6 libswresample4 \
libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri libgles2"
missing=$(for p in $APT_PKGS; do dpkg -s "$p" >/dev/null 2>&1 || echo "$p"; done)
if [ -n "$missing" ] && command -v apt-get >/dev/null; then
  echo "[setup] apt-get install $missing"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq $missing >/dev/null
fi

# --- Python 3.12 (lerobot >= 0.5 needs it; the image's default python3 is 3.11) --------------------------------
find_python() {
  for c in python3.12 python3.13 /root/.pyenv/versions/3.12*/bin/python3.12 /usr/bin/python3.12 python3; do
    if command -v "$c" >/dev/null 2>&1 && "$c" -c 'import sys; sys.exit(sys.version_info < (3, 12))' 2>/dev/null; then
      command -v "$c"; return 0
    fi
  done
  echo "[setup] no Python >= 3.12 found (install python3.12 or set PATH)" >&2; return 1
}

stamp_src=$(cat pyproject.toml scripts/setup.sh scripts/constraints.txt scripts/build_lie_learn.py | sha256sum | cut -c1-16)
if [ -f "$VENV/.hep-stamp" ] && [ "$(cat "$VENV/.hep-stamp")" = "$stamp_src" ]; then
  echo "[setup] environment up to date: $VENV"; exit 0
fi

[ -x "$VENV/bin/python" ] || { PY=$(find_python); echo "[setup] creating venv with $PY"; "$PY" -m venv "$VENV"; }
PIP=("$VENV/bin/python" -m pip --disable-pip-version-check -q)
C=(-c scripts/constraints.txt)
"${PIP[@]}" install -U pip setuptools wheel "cython>=3"
echo "[setup] torch (a few minutes on a cold pip cache)"
"${PIP[@]}" install "${C[@]}" torch torchvision "numpy>=2,<2.3"
echo "[setup] escnn with lie_learn rebuilt against numpy 2"
LIE_WHEEL=$("$VENV/bin/python" scripts/build_lie_learn.py "$VENV/wheelhouse")
"${PIP[@]}" install --no-deps --force-reinstall "$LIE_WHEEL"
"${PIP[@]}" install "${C[@]}" scipy joblib autograd pymanopt requests
"${PIP[@]}" install --no-deps "escnn==1.0.11"
echo "[setup] lerobot_policy_hep and its extras"
"${PIP[@]}" install "${C[@]}" -e ".[sim,viz,test,metaworld]"
"$VENV/bin/python" - <<'PY'
import escnn.gspaces, lerobot, metaworld, mujoco, torch  # noqa: F401  fail loudly if any piece is broken
print(f"[setup] ok: torch {torch.__version__}, lerobot {lerobot.__version__}, mujoco {mujoco.__version__}")
PY
echo "$stamp_src" > "$VENV/.hep-stamp"
