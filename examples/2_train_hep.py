"""Train HEP in plain Python on a LeRobotDataset (what ``lerobot-train --policy.type=hep`` does, in a few lines).

    python examples/1_generate_demos.py --task pick_lift --episodes 10 --root outputs/examples/demos
    python examples/2_train_hep.py --root outputs/examples/demos --steps 300 --output outputs/examples/hep

The policy settings come from the CPU preset ``lerobot_hep/configs/hep_cpu.json`` (16^3 grid, C4, DDPM-100); the
paper-size defaults are ``HEPConfig()``'s. The loss is ``L_high`` (cross-entropy of the keypose voxel) + ``L_low`` (the
diffusion noise-prediction loss in the keypose's frame); both are printed. The saved folder loads with
``HEPPolicy.from_pretrained`` and LeRobot's ``make_pre_post_processors`` (see ``3_evaluate_hep.py``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch
from lerobot.configs import FeatureType
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.utils.feature_utils import dataset_to_policy_features
from tqdm import tqdm

from lerobot_hep.policy.configuration_hep import HEPConfig
from lerobot_hep.policy.modeling_hep import HEPPolicy
from lerobot_hep.policy.processor_hep import make_hep_pre_post_processors
from lerobot_hep.presets import preset_path


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", type=Path, default=Path("outputs/examples/demos"), help="LeRobotDataset root")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument("--output", type=Path, default=Path("outputs/examples/hep"))
    args = parser.parse_args(argv)
    torch.manual_seed(0)

    dataset = LeRobotDataset("local/demos", root=args.root)
    features = dataset_to_policy_features(dataset.meta.features)
    preset = {k: v for k, v in json.loads(preset_path("hep_cpu").read_text())["policy"].items() if k != "type"}
    preset["num_points"] = features["observation.point_cloud"].shape[0]  # the dataset's cloud size
    config = HEPConfig(
        input_features={k: f for k, f in features.items() if f.type is not FeatureType.ACTION},
        output_features={k: f for k, f in features.items() if f.type is FeatureType.ACTION},
        **preset,
    )
    # dataset_meta tells the policy where the episode table (state history, action chunks, keyframes) is.
    policy = HEPPolicy(config, dataset_stats=dataset.meta.stats, dataset_meta=dataset.meta).train()
    preprocessor, postprocessor = make_hep_pre_post_processors(config, dataset.meta.stats)
    optimizer = config.get_optimizer_preset().build(policy.get_optim_params())
    scheduler = config.get_scheduler_preset().build(optimizer, args.steps)  # warm-up, then cosine decay

    loader = torch.utils.data.DataLoader(dataset, batch_size=args.batch_size, shuffle=True, drop_last=True)
    progress = tqdm(total=args.steps, desc="training")
    step = 0
    while step < args.steps:
        for batch in loader:
            loss, parts = policy.forward(preprocessor(batch))
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(policy.parameters(), config.optimizer_grad_clip_norm)
            optimizer.step()
            scheduler.step()
            step += 1
            progress.update()
            progress.set_postfix(loss_high=f"{parts['loss_high']:.3f}", loss_low=f"{parts['loss_low']:.3f}",
                                 keypose_error_m=f"{parts['keypose_error_m']:.3f}")
            if step == args.steps:
                break
    progress.close()

    policy.save_pretrained(args.output)
    preprocessor.save_pretrained(args.output)
    postprocessor.save_pretrained(args.output)
    print(f"saved the policy and its processors to {args.output}")


if __name__ == "__main__":
    main()
