"""The executor from Python: Python models under fixed-k, TempoWAM, AAC and Auto-Horizon on
TempoBench, Python environments, episode reports, Python exceptions as typed errors, and the GIL
released while Rust runs an episode.
"""

from __future__ import annotations

import json
import math
import threading
import time

import gymnasium
import numpy as np
import pytest

import tempowam as tw

MONITOR = "monitors/rpm-fastwam-s2"
STEP_M = 0.012  # metres per unit of dx, dy, dz


class LineWam:
    """Straight-line chunks from the tool point (state[0:3]) to ``state[goal]``; records its calls."""

    def __init__(self, horizon=32, execution=24, goal=slice(13, 16), samples=1, attention=False):
        self.spec = {"name": "line", "action_dim": 5, "horizon": horizon, "execution_horizon": execution,
                     "max_samples": samples, "attention": attention}
        self.horizon, self.goal = horizon, goal
        self.calls: list[tw.Observation] = []
        self.resets = 0

    def reset(self):
        self.resets += 1

    def chunk(self, state):
        tool, goal = state[0:3].astype(np.float64), state[self.goal].astype(np.float64)
        out = np.zeros((self.horizon, 5), np.float32)
        for i in range(self.horizon):
            move = np.clip((goal - tool) / STEP_M, -1.0, 1.0)
            out[i, :3], out[i, 4] = move, 1.0
            tool = tool + move * STEP_M
        return out

    def infer(self, obs):
        self.calls.append(obs)
        return self.chunk(np.asarray(obs))


def test_a_python_model_under_fixed_k_on_tempobench():
    model = LineWam()
    env = gymnasium.make("tempowam/reach-v0", setting="randomized")
    ex = tw.Executor(model, tw.fixed(4))
    assert ex.model == "line" and ex.scheme == "fixed-4"
    r = ex.run_episode(env, 5)
    assert r.success and r.stop == "success" and r.scheme == "fixed-4" and r.model == "line"
    assert r.calls == math.ceil(r.steps / 4) == len(model.calls) == len(r.chunks)
    assert model.resets == 1
    first = model.calls[0]
    assert first.seed == tw.call_seed(5, 0) and model.calls[1].seed == tw.call_seed(5, 1)
    assert first.instruction == "move the gripper to the green marker" and first.task == "reach"
    assert first.step == 0 and model.calls[1].step == 4 and first.num_samples == 1 and not first.attention
    assert first.state.dtype == np.float32 and first.state.shape == (16,) and first.image is None
    assert [c.executed for c in r.chunks[:-1]] == [4] * (r.calls - 1)
    assert r.decisions == []
    # without k, fixed runs the model's own execution horizon
    assert tw.Executor(LineWam(horizon=16, execution=6), tw.fixed()).scheme == "fixed-6"


def test_a_python_model_under_tempowam_on_tempobench():
    monitor = tw.RpmMonitor(MONITOR, runtime="ort", source="own")
    assert monitor.own_encoding
    scheme = tw.tempowam(monitor, f"{MONITOR}/calibration.json")
    ex = tw.Executor(LineWam(), scheme)
    env = gymnasium.make("tempowam/push-v0", setting="clean")
    reports = ex.run_episodes(env, [0, 1])
    for r in reports:
        assert r.scheme == "tempowam" and r.steps > 0 and r.decisions
        d = r.decisions[0]
        assert (d.call, d.t, d.u, d.n_t) == (0, 0, 10, 10)
        assert d.decision in ("continue", "replan") and isinstance(d.stage, str)
        assert 0.0 <= d.v_t <= 1.0 and d.kappa > 0 and d.delta > 0 and not d.fallback
        assert r.replans == sum(x.decision == "replan" for x in r.decisions)
    assert scheme.delta()["push"]["episodes"] == 2


def test_aac_and_auto_horizon_read_samples_and_attention_from_a_python_model():
    class Sampled(LineWam):
        def infer(self, obs):
            base = self.chunk(np.asarray(obs))
            rng = np.random.default_rng(obs.seed)
            out = {"actions": base}
            if obs.num_samples > 1:
                noise = rng.normal(0, 0.05, (obs.num_samples - 1, *base.shape)).astype(np.float32)
                out["samples"] = base[None] + noise
            if obs.attention:
                out["attention"] = np.full((self.horizon, self.horizon), 1.0 / self.horizon, np.float32)
            return out

    env = gymnasium.make("tempowam/reach-v0")
    aac = tw.aac(translation=[0, 1, 2], rotation=[3], gripper=[4])
    r = tw.Executor(Sampled(samples=5), aac).run_episode(env, 1)
    assert r.scheme.startswith("aac") and r.calls >= 1 and r.steps > 0
    r = tw.Executor(Sampled(attention=True), tw.auto_horizon()).run_episode(env, 1)
    assert r.scheme.startswith("auto-horizon") and r.steps > 0
    with pytest.raises(tw.CapabilityError) as e:
        tw.Executor(LineWam(), aac)
    assert e.value.kind == "capability" and "samples" in str(e.value)


def test_a_python_exception_in_a_model_keeps_its_traceback():
    class Broken(LineWam):
        def infer(self, obs):
            if len(self.calls) == 1:
                return self.explode()
            return super().infer(obs)

        def explode(self):
            return 1 / 0

    env = gymnasium.make("tempowam/reach-v0")
    with pytest.raises(tw.PythonError) as e:
        tw.Executor(Broken(horizon=8, execution=4), tw.fixed(2)).run_episode(env, 0)
    text = str(e.value)
    assert e.value.kind == "python" and isinstance(e.value.__cause__, ZeroDivisionError)
    assert "model `line`: infer raised" in text and "Traceback (most recent call last)" in text
    assert "in explode" in text and "ZeroDivisionError: division by zero" in text
    # with stop_on_model_error the episode ends there, the report says why
    r = tw.Executor(Broken(horizon=8, execution=4), tw.fixed(2), stop_on_model_error=True).run_episode(env, 0)
    assert r.stop == "model_error" and not r.success and r.calls == 2 and r.steps == 2
    assert "ZeroDivisionError" in r.error and "in explode" in r.error


def test_bad_model_outputs_are_typed_errors():
    env = gymnasium.make("tempowam/reach-v0")

    def run(output, **spec):
        class Model:
            def __init__(self):
                self.spec = tw.ModelSpec("bad", 5, 8, 4, **spec)

            def infer(self, obs):
                return output

        return tw.Executor(Model(), tw.fixed(4)).run_episode(env, 0)

    with pytest.raises(tw.ShapeError, match="action dim"):
        run(np.zeros((8, 3), np.float32))
    with pytest.raises(tw.ShapeError, match=r"shape \[40\]"):
        run(np.zeros(40, np.float32))
    with pytest.raises(tw.NonFiniteError, match="index 0"):
        run(np.full((8, 5), np.nan, np.float32))
    with pytest.raises(tw.RefusedError, match="without `actions`"):
        run({"chunk": np.zeros((8, 5))})
    with pytest.raises(tw.PythonError, match="reading what infer returned"):
        run("eight actions")
    with pytest.raises(TypeError, match="spec"):
        tw.Executor(object(), tw.fixed(4))
    with pytest.raises(tw.ShapeError, match="action dim of environment"):
        class Wide(LineWam):
            pass

        w = Wide()
        w.spec = dict(w.spec, action_dim=7)
        tw.Executor(w, tw.fixed(4)).run_episode(env, 0)


class Corridor:
    """A gymnasium-style environment written in Python: move x (state[0]) to the goal (state[13])."""

    def __init__(self, info=True, fail_at=None):
        self.info, self.fail_at = info, fail_at
        self.action_space = gymnasium.spaces.Box(-1, 1, (5,), np.float32)

    def obs(self):
        s = np.zeros(16, np.float32)
        s[0], s[13] = self.x, self.goal
        return s

    def reset(self, *, seed=None):
        self.x, self.goal, self.t = 0.0, 0.05 + 0.01 * (seed % 5), 0
        info = {"task": "corridor", "t_bar": 10.0, "max_steps": 40, "instruction": "go"} if self.info else {}
        return self.obs(), info

    def step(self, action):
        self.t += 1
        if self.t == self.fail_at:
            raise RuntimeError("the corridor collapsed")
        self.x += float(action[0]) * STEP_M
        near = abs(self.x - self.goal) < 0.004
        return self.obs(), float(near), near, False, {"stage": "near" if near else "far", "success": near}


def test_a_python_environment():
    model = LineWam(goal=slice(13, 16))
    r = tw.Executor(model, tw.fixed(4)).run_episode(Corridor(), 3)
    assert r.task == "corridor" and r.success and r.steps <= 40
    assert model.calls[0].instruction == "go" and model.calls[0].task == "corridor"
    # T_bar and the hard stages through arguments when info has none
    monitor = tw.RpmMonitor(MONITOR, runtime="ort", source="own")
    env = tw.Environment(Corridor(info=False), task="corridor", t_bar=10.0, max_steps=40, hard_stages={"far"})
    r = tw.Executor(LineWam(), tw.tempowam(monitor)).run_episode(env, 3)
    assert r.task == "corridor" and r.steps > 0
    assert all(d.hard == (d.stage == "far") for d in r.decisions)
    with pytest.raises(tw.ConfigError, match="t_bar"):
        tw.Executor(LineWam(), tw.fixed(4)).run_episode(tw.Environment(Corridor(info=False), max_steps=40), 0)


def test_a_python_exception_in_an_environment_ends_the_episode_with_its_traceback():
    with pytest.raises(tw.PythonError) as e:
        tw.Executor(LineWam(), tw.fixed(4)).run_episode(Corridor(fail_at=3), 0)
    assert isinstance(e.value.__cause__, RuntimeError)
    assert "environment `corridor`: step raised" in str(e.value) and "the corridor collapsed" in str(e.value)
    assert "Traceback (most recent call last)" in str(e.value)


def test_report_objects_and_to_dict():
    r = tw.Executor(LineWam(), tw.fixed(4)).run_episode(gymnasium.make("tempowam/reach-v0"), 2)
    d = r.to_dict()
    assert d == json.loads(r.to_json())
    assert {"scheme", "model", "task", "setting", "seed", "success", "stop", "steps", "calls", "total_reward",
            "model_seconds", "decide_seconds", "monitor_failures", "chunks", "decisions"} <= set(d)
    assert (d["steps"], d["calls"], d["stop"], d["seed"]) == (r.steps, r.calls, r.stop, 2)
    assert [c["executed"] for c in d["chunks"]] == [c.executed for c in r.chunks]
    lines = [json.loads(line) for line in r.trace().splitlines()]
    assert lines[-1]["event"] == "episode" and lines[-1]["calls"] == r.calls
    assert sum(line["event"] == "chunk" for line in lines) == r.calls


def test_the_gil_is_released_while_rust_runs_an_episode():
    model = tw.Model.open("zoo/fastwam-s2", runtime="ort")
    ex = tw.Executor(model, tw.fixed(8))
    env = tw.TempoBench("pick_place", "randomized")
    ex.run_episode(env, 0)  # warm up
    state = {"in_call": False, "start": 0.0, "end": 0.0}

    def episodes():
        state["in_call"], state["start"] = True, time.monotonic()
        ex.run_episodes(env, list(range(6)))
        state["in_call"], state["end"] = False, time.monotonic()

    t = threading.Thread(target=episodes)
    t.start()
    first = last = None
    while t.is_alive():
        if state["in_call"]:
            now = time.monotonic()
            first = now if first is None else first
            last = now
    t.join()
    call = state["end"] - state["start"]
    assert first is not None and (last - first) >= 0.5 * call, (last, first, call)
