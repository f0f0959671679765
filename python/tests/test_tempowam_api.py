"""Tests of the Python package ``tempowam`` (tempo-py/): the config, the schemes, specs, models by
folder and the error hierarchy. Run from the repository root after ``./scripts/setup.sh``:
``.venv/bin/python -m pytest python/tests -q``.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import tempowam as tw

ZOO = "zoo/fastwam-s2"
MONITOR = "monitors/rpm-fastwam-s2"


# --------------------------------------------------------------------------- config and schemes


def test_config_defaults_are_the_papers():
    d = tw.Config().to_dict()
    assert d["tempo"]["n_p"] == 10
    assert d["tempo"]["ema_lambda"] == 0.5
    assert d["tempo"]["delta"] == {"init": 0.8, "target": 0.95, "eta": 0.05, "min": 0.4, "max": 1.0, "beta": 0.9}
    assert d["fixed"]["k"] == 24
    assert tw.Config().max_steps is None


def test_config_from_toml_text_and_file(tmp_path):
    text = "[executor]\nmax_steps = 50\n[fixed]\nk = 8\n[tempo]\nn_p = 4\n"
    cfg = tw.Config(text)
    assert cfg.max_steps == 50 and cfg.to_dict()["fixed"]["k"] == 8
    path = tmp_path / "core.toml"
    path.write_text(cfg.to_toml())
    again = tw.Config.load(path)
    assert again.to_dict() == cfg.to_dict()
    assert tw.Config.from_toml(text).to_dict() == cfg.to_dict()


def test_config_errors_name_the_field_and_the_file(tmp_path):
    with pytest.raises(tw.ConfigError) as e:
        tw.Config.from_toml("[tempo]\nnp = 4\n", "mine.toml")
    assert e.value.kind == "config_parse"
    assert "mine.toml" in str(e.value) and "np" in str(e.value)
    with pytest.raises(tw.ConfigError) as e:
        tw.Config("[tempo]\nema_lambda = 1.5\n")
    assert e.value.kind == "config" and "tempo.ema_lambda" in str(e.value)
    with pytest.raises(tw.TempoIOError) as e:
        tw.Config.load(tmp_path / "missing.toml")
    assert e.value.kind == "io" and "missing.toml" in str(e.value)


def test_schemes_from_the_config_and_from_keyword_arguments():
    cfg = tw.Config("[fixed]\nk = 8\n[aac]\nsamples = 3\n[auto_horizon]\nhold_thr = 0.5\n")
    assert tw.fixed().params() == {"k": None}  # the model's execution horizon
    assert tw.fixed(config=tw.Config()).params() == {"k": 24}
    assert tw.fixed(config=cfg).params() == {"k": 8}
    assert tw.fixed(12, config=cfg).params() == {"k": 12}
    assert tw.aac(config=cfg).params()["samples"] == 3
    assert tw.aac(samples=7, gripper=[]).params()["samples"] == 7
    assert tw.auto_horizon(config=cfg).params()["hold_thr"] == 0.5
    assert [s.kind for s in (tw.fixed(), tw.aac(), tw.auto_horizon())] == ["fixed", "aac", "auto_horizon"]
    with pytest.raises(tw.ConfigError, match="fixed.k"):
        tw.fixed(0)
    with pytest.raises(tw.ConfigError, match="samples"):
        tw.aac(samples=1)
    with pytest.raises(tw.ConfigError, match="unknown field `sample`"):
        tw.aac(sample=5)


def test_tempowam_scheme_takes_overrides_and_its_calibration():
    monitor = tw.RpmMonitor(MONITOR, runtime="ort")
    assert monitor.name == "rpm-fastwam-s2" and not monitor.own_encoding
    scheme = tw.tempowam(monitor, f"{MONITOR}/calibration.json", n_p=10, delta={"eta": 0.1}, rate_span="slice")
    p = scheme.params()
    assert (scheme.kind, p["n_p"], p["rate_span"], p["delta"]["eta"], p["delta"]["min"]) == (
        "tempowam", 10, "slice", 0.1, 0.4)
    assert scheme.delta() == {}
    with pytest.raises(tw.ConfigError, match="tempo.n_p"):
        tw.tempowam(monitor, n_p=0)
    with pytest.raises(tw.ConfigError, match="tempo.rate_span.*expected `slice` or `elapsed`"):
        tw.tempowam(monitor, rate_span="steps")
    # a calibration of another monitor is refused when the scheme is made
    other = tw.RpmMonitor("monitors/rpm-fastwam-s", runtime="ort")
    with pytest.raises(tw.CalibrationFileError) as e:
        tw.tempowam(other, f"{MONITOR}/calibration.json")
    assert e.value.kind == "calibration_file" and "tempo monitor calibrate" in str(e.value)


def test_a_calibration_is_checked_against_the_deployment_when_the_executor_is_built():
    monitor = tw.RpmMonitor(MONITOR, runtime="ort")
    scheme = tw.tempowam(monitor, f"{MONITOR}/calibration.json", n_p=8)
    with pytest.raises(tw.CalibrationFileError, match="n_p = 10"):
        tw.Executor(tw.Model.open(ZOO), scheme)


def test_the_delta_book_persists_to_its_file(tmp_path):
    import gymnasium

    book = tmp_path / "delta.json"
    monitor = tw.RpmMonitor(MONITOR, runtime="ort")
    scheme = tw.tempowam(monitor, f"{MONITOR}/calibration.json", delta_book=book)
    env = gymnasium.make("tempowam/reach-v0")
    tw.Executor(tw.Model.open(ZOO), scheme).run_episodes(env, [0, 1])
    assert scheme.delta()["reach"]["episodes"] == 2
    assert json.loads(book.read_text())["tasks"]["reach"]["episodes"] == 2


# --------------------------------------------------------------------------- specs, models, errors


def test_model_spec_validates_and_reads_back():
    s = tw.ModelSpec("m", 5, 32, 24, max_samples=5, attention=True, feature_dim=8)
    assert (s.name, s.action_dim, s.horizon, s.execution_horizon, s.max_samples, s.attention, s.feature_dim) == (
        "m", 5, 32, 24, 5, True, 8)
    assert tw.ModelSpec("m", 5, 16).execution_horizon == 16
    with pytest.raises(tw.ConfigError, match="model.default_execution"):
        tw.ModelSpec("m", 5, 16, 20)


def test_a_zoo_model_by_folder():
    m = tw.Model.open(ZOO, runtime="ort")
    spec = m.spec
    assert (spec.name, spec.action_dim, spec.horizon, spec.execution_horizon) == ("fastwam-s2", 5, 32, 24)
    obs = tw.Observation(np.zeros(16, np.float32), instruction="move the gripper to the green marker", task="reach")
    out = m.infer(obs, seed=3)
    assert out["actions"].shape == (32, 5) and out["actions"].dtype == np.float32
    assert out["features"].shape == (spec.feature_dim,)
    again = m.infer(np.zeros(16), seed=3, instruction="move the gripper to the green marker")
    np.testing.assert_array_equal(out["actions"], again["actions"])
    other = m.infer(obs, seed=4)
    assert not np.array_equal(out["actions"], other["actions"])
    many = m.infer(obs, seed=3, num_samples=3, attention=True)
    assert many["samples"].shape == (2, 32, 5) and many["attention"].shape == (32, 32)


def test_every_error_class_is_a_tempo_error():
    classes = [
        tw.ConfigError, tw.ShapeError, tw.NonFiniteError, tw.MonitorOutputError, tw.InvalidTBarError,
        tw.CapabilityError, tw.CalibrationFileError, tw.TempoIOError, tw.BackendError,
        tw.FeatureDisabledError, tw.ModelFileError, tw.DisconnectedError, tw.RemoteError,
        tw.RefusedError, tw.PythonError,
    ]
    for c in classes:
        assert issubclass(c, tw.TempoError) and c.__module__ == "tempowam", c
    assert issubclass(tw.TempoError, Exception)


def test_errors_carry_the_rust_message_and_kind(tmp_path):
    with pytest.raises(tw.TempoIOError) as e:
        tw.Model.open(tmp_path)
    assert e.value.kind == "io" and "card.json" in str(e.value)
    (tmp_path / "card.json").write_text('{"name": "broken"}')
    with pytest.raises(tw.ModelFileError) as e:
        tw.Model.open(tmp_path)
    assert e.value.kind == "model_file" and "card.json" in str(e.value)
    with pytest.raises(tw.ConfigError, match="pick one of"):
        tw.Model.open(ZOO, runtime="onnx")
    if "tch" not in tw.runtimes():
        with pytest.raises(tw.FeatureDisabledError, match="--features tch"):
            tw.Model.open(ZOO, runtime="tch")
    with pytest.raises(tw.ConfigError, match="valid tasks"):
        tw.TempoBench("fly")
    with pytest.raises(tw.ConfigError, match="source"):
        tw.RpmMonitor(MONITOR, source="both")
    with pytest.raises(tw.ConfigError, match="pick one of"):
        tw.RpmMonitor(MONITOR, precision="fp16")
    with pytest.raises(tw.ConfigError, match="precision"):
        tw.RpmMonitor(MONITOR, runtime="burn", precision="int8")
    with pytest.raises(tw.ConfigError, match="step graph only"):
        tw.Model.open(ZOO, runtime="fused")


def test_call_seed_and_runtimes():
    assert tw.call_seed(7, 0) != tw.call_seed(7, 1)
    assert tw.call_seed(7, 2) == tw.call_seed(7, 2)
    assert {"ort", "burn"} <= set(tw.runtimes())


def test_the_monitor_runs_on_every_runtime_compiled_in():
    import gymnasium

    env = gymnasium.make("tempowam/pick_place-v0")
    model = tw.Model.open(ZOO, runtime="ort")
    first = {}
    for runtime in tw.runtimes():
        monitor = tw.RpmMonitor(MONITOR, runtime=runtime)
        scheme = tw.tempowam(monitor, f"{MONITOR}/calibration.json")
        r = tw.Executor(model, scheme, max_steps=12).run_episode(env, 0)
        assert r.stop == "step_limit" and r.steps == 12
        first[runtime] = r.decisions[0].v_t
    assert {"ort", "burn", "fused"} <= set(first)
    for runtime, v in first.items():
        assert abs(v - first["ort"]) < 1e-3, (runtime, first)
    # The fused step at int8 (weights quantised when it opens) decides the same first step.
    monitor = tw.RpmMonitor(MONITOR, runtime="fused", precision="int8")
    scheme = tw.tempowam(monitor, f"{MONITOR}/calibration.json")
    r = tw.Executor(model, scheme, max_steps=12).run_episode(env, 0)
    assert abs(r.decisions[0].v_t - first["ort"]) < 2e-3, (r.decisions[0].v_t, first)
