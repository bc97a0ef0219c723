"""Bring a checkpoint saved by an earlier lerobot-hep up to this version's HEPConfig.

    python -m lerobot_hep.policy.migrate_checkpoint outputs/train/<run>/checkpoints/002000/pretrained_model

LeRobot loads a ``config.json`` strictly: a field HEPConfig no longer has stops ``from_pretrained``, ``lerobot-eval``
and ``lerobot-train --policy.path`` with draccus' "The fields ... are not valid for HEPConfig". This rewrites the
checkpoint's ``config.json`` (and a ``train_config.json`` beside it, for ``lerobot-train --resume``) without the
removed fields that were off, which changed nothing the checkpoint learned or planned. A field that was on shaped
the weights or the plans, and no later code reproduces them: the checkpoint is then left untouched and the error
names the commit whose code runs it (``benchmarks/learning_curve.py --rev``).

A ``model.safetensors`` of lerobot-hep 0.4 or earlier holds no escnn filter bases (``filter_bases.py``); it is
rewritten with the bases escnn builds on this machine. Run it on the machine that trained the checkpoint: there they
are the bases it was trained with, and from then on the checkpoint plans the same wherever it is loaded. Idempotent.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

# Fields earlier versions of HEPConfig had: the value that left each off and the commit that added it. Why each was
# removed: docs/design.md ("What the high level reads besides the cloud") and benchmarks/results/diagnose/README.md.
REMOVED_FIELDS: dict[str, tuple[bool | float, str]] = {
    "keypose_motion_input": (False, "8aafef7"),
    "keypose_phase_input": (False, "03d843b"),
    "keypose_arrival_radius": (0.0, "6085c15"),
    "keypose_reached_radius": (0.0, "ba6d800"),
    "low_level_keypose_noise": (0.0, "6835e6d"),
    "low_level_state_yaw_noise": (0.0, "6a849d6"),
    "high_group_order": (0, "99753ca"),
}


def migrated_config(config: dict) -> tuple[dict, list[str]]:
    """A saved HEPConfig dict without its removed fields, and their names; ValueError where one was on."""
    config, dropped = dict(config), []
    for name, (off, rev) in REMOVED_FIELDS.items():
        if name not in config:
            continue
        if config[name] != off:
            raise ValueError(f"this checkpoint was made with HEPConfig.{name}={config[name]!r}, a field since removed; "
                             f"it runs on the code of commit {rev} (benchmarks/learning_curve.py --rev {rev})")
        del config[name]
        dropped.append(name)
    return config, dropped


def migrate_checkpoint(pretrained_model: str | Path) -> list[str]:
    """Rewrite ``pretrained_model/config.json`` (and ``train_config.json`` beside it) as this version loads them;
    returns the fields dropped. Nothing is written where a removed field was on (ValueError) or nothing is to drop."""
    directory = Path(pretrained_model)
    path = directory / "config.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found: pass a checkpoint's pretrained_model directory")
    config = json.loads(path.read_text())
    if config.get("type") != "hep":
        raise ValueError(f"{path} is a {config.get('type')!r} policy's config, not HEP's")
    rewritten = {path: migrated_config(config)}
    train_path = directory / "train_config.json"
    train = json.loads(train_path.read_text()) if train_path.is_file() else {}
    if train.get("policy"):
        policy, dropped = migrated_config(train["policy"])
        rewritten[train_path] = ({**train, "policy": policy}, dropped)
    for target, (content, dropped) in rewritten.items():  # every file checked before any is written
        if dropped:
            target.write_text(json.dumps(content, indent=4) + "\n")
    return rewritten[path][1]


def add_filter_bases(pretrained_model: str | Path) -> bool:
    """Rewrite ``pretrained_model/model.safetensors`` with this machine's escnn filter bases where it holds none
    (module doc); returns whether it did. A config-only directory has nothing to rewrite."""
    from safetensors import safe_open
    from safetensors.torch import save_model

    from .filter_bases import holds_filter_bases
    from .modeling_hep import HEPPolicy

    weights = Path(pretrained_model) / "model.safetensors"
    if not weights.is_file():
        return False
    with safe_open(weights, "pt") as f:
        if holds_filter_bases(f.keys()):
            return False
    save_model(HEPPolicy.from_pretrained(pretrained_model), str(weights))  # LeRobot's own writer
    return True


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("pretrained_model", type=Path, nargs="+", help="a checkpoint's pretrained_model directory")
    args = parser.parse_args(argv)
    for directory in args.pretrained_model:
        try:
            dropped = migrate_checkpoint(directory)
        except (FileNotFoundError, ValueError) as e:
            raise SystemExit(f"{directory}: {e}") from None
        done = [f"dropped {', '.join(dropped)} (off)"] if dropped else []
        if add_filter_bases(directory):
            done.append("added this machine's escnn filter bases to model.safetensors")
        print(f"{directory}: " + ("; ".join(done) or "up to date"))


if __name__ == "__main__":
    main()
