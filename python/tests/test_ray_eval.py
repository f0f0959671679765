"""The Ray driver of sharded evaluation (tempowam.ray_eval) on a local Ray cluster: the merged
summary equals the single-process run's, and a shard that fails is retried by Ray and resumes its
partial folder. Uses the toy (backbone `mock`) and this checkout's `tempo` build; bounded in time."""

from __future__ import annotations

import importlib.util
import json
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SPEC = importlib.util.spec_from_file_location("ray_eval", ROOT / "tempo-py/python/tempowam/ray_eval.py")
ray_eval = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(ray_eval)


@pytest.fixture(scope="module")
def tempo() -> str:
    return ray_eval.find_tempo()


def summary(folder: Path):
    return ray_eval.without_timings(json.loads((folder / "summary.json").read_text()))


def test_sharded_over_ray_equals_the_single_process_run(tmp_path, tempo):
    config = tmp_path / "toy.toml"
    config.write_text("trials = 4\n")
    single = tmp_path / "single"
    subprocess.run([tempo, "eval", "--config", str(config), "--out", str(single), "--threads", "1"], cwd=ROOT,
                   check=True, capture_output=True, timeout=120)
    marker = tmp_path / "cut-once"
    result = ray_eval.evaluate(str(config), 3, str(tmp_path / "ray"), tempo=tempo, num_cpus=2, cwd=str(ROOT),
                               fail_once={2: str(marker)})
    assert marker.exists(), "the test hook did not cut shard 2"
    assert summary(Path(result["merged"])) == summary(single)
    # The retried shard resumed its partial folder: 8 of its 16 episodes were there already.
    by_shard = {s["shard"]: s["summary"] for s in result["shards"]}
    assert "8 episodes run, 8 found done (resumed)" in by_shard["2/3"], by_shard
    assert "16 episodes run, 0 found done" in by_shard["1/3"], by_shard
    assert "merged 3 shards (48 episodes)" in result["report"]


def test_bad_arguments_are_refused(tmp_path, tempo, capsys):
    with pytest.raises(SystemExit):
        ray_eval.main(["--config", str(tmp_path / "none.toml"), "--shards", "0", "--out", str(tmp_path / "o"),
                       "--tempo", tempo])
    assert "--shards 0: must be at least 1" in capsys.readouterr().err


def test_a_missing_binary_says_how_to_get_one(tmp_path, monkeypatch):
    monkeypatch.delenv("TEMPO_BIN", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.setattr(ray_eval, "ROOT", tmp_path)
    with pytest.raises(FileNotFoundError, match="cannot find the tempo binary: build it"):
        ray_eval.find_tempo(None)
