"""Running this project's and LeRobot's command lines as stages of a longer job (quickstart, benchmark grid)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path


def console_script(name: str) -> str:
    """A console script of this environment (``lerobot-train``, ``lerobot-eval``), found next to the interpreter."""
    path = Path(sys.executable).with_name(name)
    return str(path) if path.exists() else name


def run_stage(cmd: list[str], log: Path | None = None, env: dict[str, str] | None = None) -> None:
    """Run ``cmd`` offline, streaming its output (progress bars included) to the console and, optionally, ``log``.

    ``env`` replaces the environment (default: this process's). Raises ``SystemExit`` naming the command (and the
    log) when it fails.
    """
    print(f"\n$ {' '.join(cmd)}", flush=True)
    env = dict(os.environ if env is None else env)
    env.update(HF_HUB_OFFLINE="1", MUJOCO_GL=env.get("MUJOCO_GL", "egl"))
    with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, text=True, bufsize=1) as p:
        sink = log.open("a") if log else None
        try:
            for line in p.stdout:
                sys.stdout.write(line)
                if sink:
                    sink.write(line)
        finally:
            if sink:
                sink.close()
    if p.returncode != 0:
        where = f" (log: {log})" if log else ""
        raise SystemExit(f"command failed with exit code {p.returncode}{where}:\n{' '.join(cmd)}")
