"""TempoBench as gymnasium environments (``tempowam.gym``): registration, spaces, ``info``,
determinism, termination and truncation, and when the executor drives one natively.
"""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

import tempowam as tw
from tempowam.gym import TempoBenchEnv, native_of


def test_every_task_is_registered():
    tasks = tw.TempoBench.tasks()
    assert "pick_place" in tasks and "reach" in tasks
    for task in tasks:
        assert f"tempowam/{task}-v0" in gymnasium.registry


def test_make_reset_and_step():
    env = gymnasium.make("tempowam/pick_place-v0", setting="randomized")
    assert env.observation_space.shape == (16,) and env.observation_space.dtype == np.float32
    assert env.action_space.shape == (5,) and env.action_space.dtype == np.float32
    state, info = env.reset(seed=7)
    assert state.dtype == np.float32 and state.shape == (16,)
    assert info["task"] == "pick_place" and info["setting"] == "randomized" and info["step"] == 0
    assert info["t_bar"] > 0 and info["max_steps"] == 200 and not info["success"]
    assert isinstance(info["stage"], str) and isinstance(info["hard"], bool)
    state2, reward, terminated, truncated, info = env.step(np.zeros(5, np.float32))
    assert state2.shape == (16,) and reward == 0.0 and not terminated and not truncated and info["step"] == 1
    # float64 actions and lists are converted
    env.step([0.0, 0.0, 0.0, 0.0, 1.0])
    env.step(np.zeros(5))


def test_the_same_seed_gives_the_same_episode():
    a, b = gymnasium.make("tempowam/push-v0", setting="randomized"), gymnasium.make("tempowam/push-v0", setting="randomized")
    rng = np.random.default_rng(0)
    sa, _ = a.reset(seed=11)
    sb, _ = b.reset(seed=11)
    np.testing.assert_array_equal(sa, sb)
    for _ in range(20):
        action = rng.uniform(-1, 1, 5).astype(np.float32)
        np.testing.assert_array_equal(a.step(action)[0], b.step(action)[0])
    sc, _ = a.reset(seed=12)
    assert not np.array_equal(sa, sc)


def test_truncated_at_the_step_limit_and_terminated_on_success():
    env = gymnasium.make("tempowam/reach-v0")
    env.reset(seed=0)
    native = native_of(env)
    for step in range(1, native.max_steps + 1):
        _, _, terminated, truncated, _ = env.step(np.zeros(5, np.float32))
        assert not terminated
        assert truncated == (step == native.max_steps)
    env.reset(seed=0)
    for _ in range(native.max_steps):
        _, reward, terminated, truncated, info = env.step(native.expert_action())
        if terminated:
            break
    assert terminated and info["success"] and reward == 1.0 and not truncated


def test_a_seedless_reset_draws_from_the_environments_generator():
    env = gymnasium.make("tempowam/reach-v0")
    s0, _ = env.reset(seed=5)
    first, _ = env.reset()
    env.reset(seed=5)
    again, _ = env.reset()
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, s0)


def test_native_of_sees_through_passive_wrappers_only():
    env = gymnasium.make("tempowam/reach-v0")
    assert isinstance(native_of(env), tw.TempoBench)
    assert native_of(TempoBenchEnv("reach")) is not None
    wrapped = gymnasium.wrappers.ClipAction(env)
    assert native_of(wrapped) is None
    assert native_of(object()) is None


def test_an_unknown_setting_is_a_config_error():
    with pytest.raises(tw.ConfigError, match="setting"):
        gymnasium.make("tempowam/reach-v0", setting="noisy")
