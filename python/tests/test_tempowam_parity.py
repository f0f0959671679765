"""Parity: TempoBench driven from Python through the gymnasium wrapper gives the episodes of the
Rust-native run, with a zoo model (same seeds, same outcomes, same calls, same decisions).

The same episodes run four ways: by ``tempo eval`` (the command line, built by ``cargo run``: its
``results.jsonl``); by the executor on the gymnasium environment, which it drives natively; by the
executor on the same environment as a Python environment (``tempowam.Environment``: every reset and
step goes through gymnasium's ``reset`` / ``step`` in Python); and, for fixed-k, by a loop written in
Python that calls ``Model.infer`` and ``env.step`` itself.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import gymnasium
import pytest

import tempowam as tw

ZOO = "zoo/fastwam-s2"
MONITOR = "monitors/rpm-fastwam-s2"
SEEDS = [0, 1, 2, 3]
ROOT = Path(__file__).resolve().parents[2]
EVAL_CONFIG = f"""
seed = 0
trials = {len(SEEDS)}
backbones = ["fastwam"]
runtimes = ["ort"]
schemes = ["fixed:24", "tempowam"]
tasks = ["pick_place"]
settings = ["randomized"]
"""


@pytest.fixture(scope="module")
def model():
    return tw.Model.open(ZOO, runtime="ort")


def tempowam_scheme():
    monitor = tw.RpmMonitor(MONITOR, runtime="ort")
    return tw.tempowam(monitor, f"{MONITOR}/calibration.json")


@pytest.mark.parametrize("scheme", ["fixed", "tempowam"])
def test_the_gymnasium_environment_in_python_gives_the_native_episodes(model, scheme):
    make = (lambda: tw.fixed(24)) if scheme == "fixed" else tempowam_scheme
    env = gymnasium.make("tempowam/pick_place-v0", setting="randomized")
    native_scheme, python_scheme = make(), make()
    native = tw.Executor(model, native_scheme).run_episodes(env, SEEDS)
    through_python = tw.Executor(model, python_scheme).run_episodes(tw.Environment(env), SEEDS)
    for a, b in zip(native, through_python, strict=True):
        assert a.trace() == b.trace()
        assert (a.success, a.steps, a.calls, a.stop) == (b.success, b.steps, b.calls, b.stop)
    assert native_scheme.delta() == python_scheme.delta()
    # the episodes are not all alike: the comparison has something to compare
    assert len({(r.steps, r.calls) for r in native}) > 1
    if scheme == "tempowam":
        assert any(r.decisions for r in native)


def run_fixed_in_python(model, env, seed, k):
    """Fixed-k written in Python: one call per chunk, its first k actions, until the episode ends."""
    state, info = env.reset(seed=seed)
    steps = calls = 0
    executed = []
    while True:
        obs = tw.Observation(state, instruction=info["instruction"], task=info["task"], step=info["step"])
        actions = model.infer(obs, seed=tw.call_seed(seed, calls))["actions"]
        calls += 1
        ran = 0
        for action in actions[:k]:
            state, reward, terminated, truncated, info = env.step(action)
            steps, ran = steps + 1, ran + 1
            if terminated or truncated:
                executed.append(ran)
                return {"success": info["success"], "steps": steps, "calls": calls, "executed": executed}
        executed.append(ran)


def test_a_fixed_k_loop_written_in_python_gives_the_native_episodes(model):
    env = gymnasium.make("tempowam/pick_place-v0", setting="randomized")
    executor = tw.Executor(model, tw.fixed(24))
    for seed in SEEDS:
        r = executor.run_episode(env, seed)
        mine = run_fixed_in_python(model, env, seed, 24)
        assert mine == {"success": r.success, "steps": r.steps, "calls": r.calls,
                        "executed": [c.executed for c in r.chunks]}, seed


def test_the_gymnasium_environment_gives_the_episodes_of_tempo_eval(model, tmp_path):
    """`tempo eval` runs fastwam (zoo/fastwam-s2) with its monitor and calibration, as above."""
    config = tmp_path / "eval.toml"
    config.write_text(EVAL_CONFIG)
    cmd = ["cargo", "run", "--locked", "--quiet", "--bin", "tempo", "--", "eval", "--config", str(config),
           "--out", str(tmp_path / "run"), "--threads", "1"]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr
    results = [json.loads(line) for line in (tmp_path / "run" / "results.jsonl").read_text().splitlines()]
    env = gymnasium.make("tempowam/pick_place-v0", setting="randomized")
    ours = {
        "fixed:24": tw.Executor(model, tw.fixed(24)).run_episodes(env, SEEDS),
        "tempowam": tw.Executor(model, tempowam_scheme()).run_episodes(env, SEEDS),
    }
    keys = ["model", "task", "setting", "seed", "success", "stop", "steps", "calls", "total_reward",
            "monitor_failures", "chunks", "decisions"]
    assert len(results) == 2 * len(SEEDS)
    for line in results:
        mine = ours[line["scheme"]][SEEDS.index(line["seed"])].to_dict()
        assert {k: mine[k] for k in keys} == {k: line[k] for k in keys}, (line["scheme"], line["seed"])
    assert any(line["decisions"] for line in results)
