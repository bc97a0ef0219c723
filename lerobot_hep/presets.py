"""The training presets shipped inside the package (``lerobot_hep/configs/*.json``).

``preset_path("hep_cpu")`` is a real file, usable as ``lerobot-train --config_path=...`` from any directory, also
when the package is installed rather than run from a checkout (where ``configs/`` links to the same files).
"""

from __future__ import annotations

import atexit
from contextlib import ExitStack
from importlib import resources
from pathlib import Path

# Keeps any file importlib.resources had to extract (e.g. from a zipped install) until the interpreter exits.
_extracted = ExitStack()
atexit.register(_extracted.close)


def preset_names() -> list[str]:
    """The shipped presets, e.g. ``["hep_cpu", "hep_metaworld_cpu"]``."""
    folder = resources.files(__package__) / "configs"
    return sorted(f.name.removesuffix(".json") for f in folder.iterdir() if f.name.endswith(".json"))


def preset_path(name: str) -> Path:
    """Filesystem path of the preset ``name`` (``"hep_cpu"`` or ``"hep_cpu.json"``)."""
    stem = name.removesuffix(".json")
    file = resources.files(__package__) / "configs" / f"{stem}.json"
    if not file.is_file():
        raise FileNotFoundError(f"no preset {name!r} in lerobot_hep/configs (have {preset_names()})")
    return _extracted.enter_context(resources.as_file(file))
