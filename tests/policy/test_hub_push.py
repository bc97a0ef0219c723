"""`lerobot-train --policy.push_to_hub=true` up to the upload: what reaches the Hub, and that it loads back.

There is no network here, so the Hub is the boundary: ``LocalHub`` stands in for ``huggingface_hub.HfApi``
(``create_repo`` / ``upload_folder``, the two calls LeRobot's push path makes) and stores each upload, filtered by the
caller's allow/ignore patterns exactly as the Hub would, in a local folder. The model card's YAML check, which
posts to huggingface.co, is replaced by a local parse of the same metadata. Everything else is LeRobot's own code:
``train`` -> ``policy.push_model_to_hub`` -> ``preprocessor/postprocessor.push_to_hub``.
"""

from __future__ import annotations

import fnmatch
import json
import shutil
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch
import yaml

from lerobot_hep.policy.modeling_hep import HEPPolicy

from .synthetic_data import episode
from .test_lerobot_cli import tiny_dataset_and_config
from .test_policy import N_POINTS

REPO_ID = "hep-user/hep_tiny_pick"


class LocalHub:
    """``HfApi`` stand-in: repositories are folders under ``root``; ``uploads`` records every upload call."""

    root: Path
    uploads: list[dict] = []

    def __init__(self, *args, **kwargs):
        pass

    def create_repo(self, repo_id: str, private: bool | None = None, exist_ok: bool = False, **kwargs):
        repo = self.root / repo_id
        if repo.exists() and not exist_ok:
            raise FileExistsError(repo_id)
        repo.mkdir(parents=True, exist_ok=True)
        return SimpleNamespace(repo_id=repo_id)

    def upload_folder(self, repo_id: str, folder_path, allow_patterns=None, ignore_patterns=None, **kwargs):
        def listed(name: str, patterns) -> bool:
            patterns = [patterns] if isinstance(patterns, str) else patterns or []
            return any(fnmatch.fnmatch(name, p) for p in patterns)

        folder, repo = Path(folder_path), self.root / repo_id
        assert repo.is_dir(), f"upload to {repo_id} before create_repo"
        files = []
        for path in sorted(p for p in folder.rglob("*") if p.is_file()):
            name = path.relative_to(folder).as_posix()
            if (allow_patterns is None or listed(name, allow_patterns)) and not listed(name, ignore_patterns):
                (repo / name).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(path, repo / name)
                files.append(name)
        LocalHub.uploads.append({"repo_id": repo_id, "files": files, **kwargs})
        url = f"https://huggingface.co/{repo_id}"
        return SimpleNamespace(repo_url=SimpleNamespace(url=url), commit_url=f"{url}/commit/local", oid="local")


def validate_card_offline(card, repo_type=None):
    """The metadata check huggingface.co would run, done locally: the card's YAML header parses to a mapping."""
    header = card.content.split("---")[1]
    assert isinstance(yaml.safe_load(header), dict)


@pytest.fixture
def local_hub(tmp_path, monkeypatch):
    import lerobot.policies.pretrained
    import lerobot.utils.hub
    from huggingface_hub import RepoCard

    LocalHub.root, LocalHub.uploads = tmp_path / "hub", []
    monkeypatch.setattr(lerobot.policies.pretrained, "HfApi", LocalHub)  # policy weights, config, card
    monkeypatch.setattr(lerobot.utils.hub, "HfApi", LocalHub)  # processor pipelines (lerobot's HubMixin)
    monkeypatch.setattr(RepoCard, "validate", validate_card_offline)
    return LocalHub


def test_push_to_hub_uploads_a_loadable_policy(tmp_path, monkeypatch, local_hub):
    from lerobot.policies.factory import make_pre_post_processors
    from lerobot.scripts import lerobot_train

    root, config = tiny_dataset_and_config(tmp_path)  # push_to_hub is switched on below, on the command line
    out = tmp_path / "run"
    monkeypatch.setattr(sys, "argv", [
        "lerobot-train", f"--config_path={config}", "--dataset.repo_id=local/hep_synthetic",
        f"--dataset.root={root}", f"--output_dir={out}", "--steps=2", "--save_freq=2", "--batch_size=2",
        "--num_workers=0", "--wandb.enable=false", "--policy.push_to_hub=true", f"--policy.repo_id={REPO_ID}"])
    lerobot_train.train()

    repo = local_hub.root / REPO_ID
    assert [u["repo_id"] for u in local_hub.uploads] == [REPO_ID] * 3  # policy, preprocessor, postprocessor
    uploaded = {p.relative_to(repo).as_posix() for p in repo.rglob("*") if p.is_file()}
    assert {"model.safetensors", "config.json", "train_config.json", "README.md", "policy_preprocessor.json",
            "policy_postprocessor.json"} <= uploaded
    card = (repo / "README.md").read_text()
    assert "hep" in yaml.safe_load(card.split("---")[1])["tags"]
    assert json.loads((repo / "config.json").read_text())["type"] == "hep"

    # What was uploaded is the trained checkpoint: same weights, and the same actions from the same seed.
    checkpoint = out / "checkpoints" / "last" / "pretrained_model"
    clouds, states, _ = episode(seed=5, num_points=N_POINTS)
    obs = {"observation.point_cloud": torch.from_numpy(clouds[0]).float(),
           "observation.state": torch.from_numpy(states[0]).float()}
    actions = []
    for path in (checkpoint, repo):
        loaded = HEPPolicy.from_pretrained(path).eval()
        pre, post = make_pre_post_processors(loaded.config, pretrained_path=str(path))
        torch.manual_seed(7)
        actions.append(post(loaded.select_action(pre(dict(obs)))))
    assert actions[0].shape == (1, 10) and torch.isfinite(actions[0]).all()
    assert torch.equal(actions[0], actions[1])
