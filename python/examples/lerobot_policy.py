"""A LeRobot policy under TempoWAM on a TempoBench task.

``tempowam.lerobot.LeRobotWam`` makes a LeRobot ``PreTrainedPolicy`` a World Action Model: every
call runs its ``predict_action_chunk`` once, and the scheme decides how much of the chunk to
execute. The trained progress monitor runs its own encoder (``source="own"``), since a LeRobot
policy has no features for it. Without ``--policy`` the policy is a small ACT built in code with
random weights (it shows the plumbing, not a skill); with ``--policy DIR`` it is
``ACTPolicy.from_pretrained(DIR)``, a policy trained on TempoBench's state (16 values, as
``observation.state`` and / or ``observation.environment_state``) and action (5 values), with the
pre- and post-processors saved beside it.

Run from the repository root after ``./scripts/setup.sh`` (LeRobot lives in ``.venv-lerobot``)::

    .venv-lerobot/bin/python python/examples/lerobot_policy.py [--episodes N] [--task T] [--policy DIR]

It prints one line per episode and a summary per scheme, TempoWAM beside Fixed-k at the policy's
``n_action_steps`` on the same seeds.
"""

from __future__ import annotations

import argparse
import sys

import gymnasium
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.act.configuration_act import ACTConfig
from lerobot.policies.act.modeling_act import ACTPolicy

import tempowam
from tempowam.lerobot import LeRobotWam

MONITOR = "monitors/rpm-fastwam-s2"


def random_act(seed: int, **overrides) -> ACTPolicy:
    """A small ACT on TempoBench's state with random weights (no download); ``overrides`` are
    further ``ACTConfig`` fields."""
    config = ACTConfig(
        input_features={
            "observation.state": PolicyFeature(FeatureType.STATE, (16,)),
            "observation.environment_state": PolicyFeature(FeatureType.ENV, (16,)),
        },
        output_features={"action": PolicyFeature(FeatureType.ACTION, (5,))},
        chunk_size=32,
        n_action_steps=24,
        dim_model=64,
        n_heads=4,
        dim_feedforward=128,
        n_encoder_layers=1,
        n_decoder_layers=1,
        use_vae=False,
        pretrained_backbone_weights=None,
        device="cpu",
        **overrides,
    )
    torch.manual_seed(seed)
    return ACTPolicy(config)


def load(args: argparse.Namespace) -> LeRobotWam:
    if args.policy is None:
        return LeRobotWam(random_act(args.seed))
    from lerobot.policies.factory import make_pre_post_processors

    policy = ACTPolicy.from_pretrained(args.policy)
    pre, post = make_pre_post_processors(policy.config, pretrained_path=args.policy)
    return LeRobotWam(policy, preprocessor=pre, postprocessor=post)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--task", default="reach")
    parser.add_argument("--setting", default="clean", choices=["clean", "randomized"])
    parser.add_argument("--policy", help="a saved LeRobot ACT policy folder (default: random weights)")
    parser.add_argument("--seed", type=int, default=0, help="the random policy's weight seed")
    args = parser.parse_args(argv)

    wam = load(args)
    env = gymnasium.make(f"tempowam/{args.task}-v0", setting=args.setting)
    monitor = tempowam.RpmMonitor(MONITOR, runtime="ort", source="own")
    schemes = {
        "tempowam": tempowam.tempowam(monitor, f"{MONITOR}/calibration.json"),
        f"fixed-{wam.spec.execution_horizon}": tempowam.fixed(),
    }
    seeds = list(range(args.episodes))
    for name, scheme in schemes.items():
        reports = tempowam.Executor(wam, scheme).run_episodes(env, seeds)
        for r in reports:
            print(f"{name:9} seed {r.seed}: success={r.success} steps={r.steps} calls={r.calls} replans={r.replans}")
        solved = sum(r.success for r in reports)
        calls = sum(r.calls for r in reports) / len(reports)
        print(f"{name:9} {wam.spec.name}: solved {solved}/{len(reports)}, {calls:.1f} policy calls per episode")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
