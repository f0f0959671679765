"""A LeRobot policy as a World Action Model (tempowam.lerobot.LeRobotWam), under Fixed-k and
TempoWAM on a TempoBench gymnasium environment.

The policy is LeRobot's ACT, built in code with random weights (no hub download), small enough for
a CPU test. Runs in .venv-lerobot (scripts/setup-lerobot.sh), which has LeRobot and the torch it
pins; the test command runs it beside the main suite.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import gymnasium
import numpy as np
import pytest
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.act.modeling_act import ACTPolicy
from lerobot.policies.act.processor_act import make_act_pre_post_processors

import tempowam as tw
from tempowam.lerobot import LeRobotWam

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
import lerobot_policy  # noqa: E402  (python/examples/lerobot_policy.py)

MONITOR = "monitors/rpm-fastwam-s2"
STATE, ACTION, HORIZON, EXECUTE = 16, 5, 32, 24


def act_policy(seed: int = 0, **overrides) -> ACTPolicy:
    """The example's small ACT on TempoBench's state, with random weights."""
    return lerobot_policy.random_act(seed, **overrides)


class Recording(gymnasium.Wrapper):
    """Records the states the policy saw and the actions executed (a Python environment, so the
    executor drives it through Python)."""

    def __init__(self, env):
        super().__init__(env)
        self.states: list[np.ndarray] = []
        self.actions: list[np.ndarray] = []

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.states, self.actions = [obs.copy()], []
        return obs, info

    def step(self, action):
        self.actions.append(np.array(action, np.float32))
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.states.append(obs.copy())
        return obs, reward, terminated, truncated, info


def direct_chunk(policy: ACTPolicy, state: np.ndarray) -> np.ndarray:
    """The chunk LeRobot's own call gives for ``state``, without the adapter."""
    s = torch.from_numpy(state).unsqueeze(0)
    batch = {"observation.state": s, "observation.environment_state": s, "task": ["x"]}
    return policy.predict_action_chunk(batch)[0].numpy()


def test_the_spec_comes_from_the_policy_config():
    wam = LeRobotWam(act_policy())
    spec = wam.spec
    assert (spec.name, spec.action_dim, spec.horizon, spec.execution_horizon) == ("lerobot-act", 5, 32, 24)
    assert LeRobotWam(act_policy(), execution_horizon=8, name="mine").spec.execution_horizon == 8


def test_fixed_k_executes_the_policys_own_chunks():
    policy = act_policy()
    env = Recording(gymnasium.make("tempowam/reach-v0", setting="clean"))
    report = tw.Executor(LeRobotWam(policy), tw.fixed()).run_episode(env, 3)
    assert report.model == "lerobot-act" and report.scheme == "fixed-24"
    assert report.calls == math.ceil(report.steps / EXECUTE) == len(report.chunks)
    assert len(env.actions) == report.steps > EXECUTE
    # Each chunk's executed actions are what predict_action_chunk returns on the state at its call
    # (clipped to the action range by the simulation, not by the adapter).
    for chunk in report.chunks:
        want = direct_chunk(policy, env.states[chunk.u])[: chunk.executed]
        got = np.stack(env.actions[chunk.u : chunk.u + chunk.executed])
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)


def test_tempowam_monitors_a_lerobot_policy_and_is_deterministic():
    monitor = tw.RpmMonitor(MONITOR, runtime="ort", source="own")
    env = gymnasium.make("tempowam/pick_place-v0", setting="randomized")

    def run():  # a fresh scheme each time: delta' adapts across a scheme's episodes
        scheme = tw.tempowam(monitor, f"{MONITOR}/calibration.json")
        return tw.Executor(LeRobotWam(act_policy()), scheme).run_episodes(env, [0, 1])

    runs = [run(), run()]
    for report in runs[0]:
        assert report.scheme == "tempowam" and report.calls >= 1 and report.decisions
        assert all(np.isfinite(d.v_t) for d in report.decisions)
        # TempoWAM runs the prefix n_p = 10 of every chunk before its first decision
        assert all(c.executed >= min(10, c.horizon) or c.end == "episode_end" for c in report.chunks)
    assert [r.trace() for r in runs[0]] == [r.trace() for r in runs[1]]


def test_lerobots_processors_normalise_the_batch_and_unnormalise_the_chunk():
    policy = act_policy()
    mean, std = np.linspace(-1, 1, ACTION).astype(np.float32), np.full(ACTION, 0.5, np.float32)
    stats = {
        "observation.state": {"mean": torch.zeros(STATE), "std": torch.ones(STATE)},
        "observation.environment_state": {"mean": torch.zeros(STATE), "std": torch.ones(STATE)},
        "action": {"mean": torch.from_numpy(mean), "std": torch.from_numpy(std)},
    }
    pre, post = make_act_pre_post_processors(policy.config, dataset_stats=stats)
    wam = LeRobotWam(policy, preprocessor=pre, postprocessor=post)
    env = Recording(gymnasium.make("tempowam/reach-v0"))
    report = tw.Executor(wam, tw.fixed(4), max_steps=8).run_episode(env, 0)
    assert report.steps == 8 and report.calls == 2
    raw = direct_chunk(policy, env.states[0])
    want = np.clip(raw * std + mean, -1.0, 1.0)  # MEAN_STD unnormalisation, then the env's clip
    got = np.clip(np.stack(env.actions[:4]), -1.0, 1.0)
    np.testing.assert_allclose(got, want[:4], rtol=0, atol=1e-5)


def test_a_sampling_policy_gets_the_calls_seed():
    class Noisy(torch.nn.Module):
        config = act_policy().config

        def __init__(self):
            super().__init__()
            self.w = torch.nn.Parameter(torch.zeros(1))

        def reset(self):
            pass

        def predict_action_chunk(self, batch):
            return torch.rand(1, HORIZON, ACTION)

    wam = LeRobotWam(Noisy())

    class Obs:
        def __init__(self, seed):
            self.seed, self.instruction, self.image = seed, "x", None

        def __array__(self, dtype=None, copy=None):
            return np.zeros(STATE, np.float32)

    torch.manual_seed(123)
    before = torch.rand(1)
    a, b, c = wam.infer(Obs(7)), wam.infer(Obs(7)), wam.infer(Obs(8))
    torch.manual_seed(123)
    assert torch.equal(torch.rand(1), before)  # the call's seed did not leak into the global generator
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_bad_policies_and_inputs_are_refused_with_what_to_do():
    with pytest.raises(TypeError, match="predict_action_chunk"):
        LeRobotWam(object())
    stacking = act_policy()  # as a diffusion policy with an observation history would be
    stacking.config.n_obs_steps = 2
    with pytest.raises(ValueError, match="n_obs_steps = 2"):
        LeRobotWam(stacking)
    with pytest.raises(ValueError, match="not input features"):
        LeRobotWam(act_policy(), inputs={"observation.images.top": lambda obs: obs.image})
    # A state of another size: the episode ends with the adapter's message, as a PythonError
    policy = act_policy()
    policy.config.input_features["observation.state"] = PolicyFeature(FeatureType.STATE, (14,))
    env = gymnasium.make("tempowam/reach-v0")
    with pytest.raises(tw.PythonError, match=r"expects shape \(14,\)"):
        tw.Executor(LeRobotWam(policy), tw.fixed()).run_episode(env, 0)
    # An image policy on an environment without a camera
    image_policy = act_policy()
    image_policy.config.input_features["observation.image"] = PolicyFeature(FeatureType.VISUAL, (3, 8, 8))
    with pytest.raises(tw.PythonError, match="gives none"):
        tw.Executor(LeRobotWam(image_policy), tw.fixed()).run_episode(env, 0)
    # NaN from the policy is the executor's typed error, before any action runs
    wam = LeRobotWam(act_policy(), postprocessor=lambda chunk: chunk * float("nan"))
    with pytest.raises(tw.NonFiniteError):
        tw.Executor(wam, tw.fixed()).run_episode(env, 0)


def test_the_example_runs_a_saved_policy_with_its_processors(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")  # a local folder: nothing may be fetched
    policy = act_policy(seed=5)
    stats = {key: {"mean": torch.zeros(n), "std": torch.ones(n)} for key, n in
             [("observation.state", STATE), ("observation.environment_state", STATE), ("action", ACTION)]}
    pre, post = make_act_pre_post_processors(policy.config, dataset_stats=stats)
    policy.save_pretrained(tmp_path)
    pre.save_pretrained(tmp_path)
    post.save_pretrained(tmp_path)
    assert lerobot_policy.main(["--policy", str(tmp_path), "--episodes", "1"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert any(line.startswith("tempowam") and "lerobot-act: solved" in line for line in lines)
    assert any(line.startswith("fixed-24") and "lerobot-act: solved" in line for line in lines)
    # the loaded policy is the saved one: its first chunk is the saved policy's
    wam = lerobot_policy.load(lerobot_policy.argparse.Namespace(policy=str(tmp_path), seed=0))
    state = np.linspace(-0.3, 0.3, STATE).astype(np.float32)

    class Obs:
        seed, instruction, image = 0, "x", None

        def __array__(self, dtype=None, copy=None):
            return state

    np.testing.assert_allclose(wam.infer(Obs()), direct_chunk(policy, state), rtol=0, atol=1e-5)
