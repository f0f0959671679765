"""A small reader for LeRobot datasets (v3.0, and v2.1) with low-dimensional features only.

    ds = LeRobotDataset("runs/demos/clean")
    ds.states [N, S] float32, ds.actions [N, A] float32, ds.task_index [N] int64,
    ds.episodes: list of Episode(index, start, end, task_index) over those rows (sorted by
    episode, then frame), ds.instructions (in task-index order), ds.stats (meta/stats.json).
    ds.images() [N, H, W, 3] uint8: the camera frames (feature observation.image, PNG), same rows.

    pooled = pool_stats([ds1.stats["observation.state"], ds2.stats["observation.state"]])

v3.0 layout: meta/info.json, meta/stats.json, meta/tasks.parquet (task_index + the instruction as
the pandas index column `__index_level_0__`, or a `task` column), meta/episodes/chunk-*/file-*.parquet,
data/chunk-*/file-*.parquet with the columns observation.state, action, frame_index, episode_index,
index, task_index. v2.1 layout: data/chunk-*/episode_*.parquet, meta/tasks.jsonl
({"task_index", "task"} per line) and meta/stats.json (or meta/episodes_stats.jsonl).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

STATE = "observation.state"
ACTION = "action"
IMAGE = "observation.image"


class DatasetError(RuntimeError):
    pass


@dataclass
class Episode:
    index: int  # episode_index in its dataset
    start: int  # first row (inclusive) in the dataset's frame arrays
    end: int  # one past the last row
    task_index: int

    @property
    def length(self) -> int:
        return self.end - self.start


def _fixed_list(col: pa.ChunkedArray, width: int, what: str) -> np.ndarray:
    arr = col.combine_chunks()
    if pa.types.is_fixed_size_list(arr.type) or pa.types.is_list(arr.type) or pa.types.is_large_list(arr.type):
        flat = arr.flatten().to_numpy(zero_copy_only=False)
    else:
        raise DatasetError(f"column {what} has type {arr.type}, expected a list of floats")
    if flat.size != len(arr) * width:
        raise DatasetError(f"column {what}: {flat.size} values for {len(arr)} rows of width {width}")
    return flat.astype(np.float32, copy=False).reshape(len(arr), width)


def pool_stats(stats: list[dict], counts: list[int] | None = None) -> dict:
    """Pools per-dataset {mean, std, count} by count: the pooled mean and pooled population std."""
    if not stats:
        raise ValueError("pool_stats needs at least one entry")
    ns = []
    for i, s in enumerate(stats):
        c = counts[i] if counts is not None else s.get("count")
        if isinstance(c, (list, tuple)):
            c = c[0]
        if c is None:
            raise DatasetError("stats entry without a count: pass counts=")
        ns.append(float(c))
    n = np.asarray(ns)
    means = np.stack([np.asarray(s["mean"], np.float64) for s in stats])
    stds = np.stack([np.asarray(s["std"], np.float64) for s in stats])
    total = n.sum()
    mean = (n[:, None] * means).sum(0) / total
    var = (n[:, None] * (stds ** 2 + (means - mean) ** 2)).sum(0) / total
    return {"mean": mean.tolist(), "std": np.sqrt(np.maximum(var, 0.0)).tolist(), "count": int(total)}


class LeRobotDataset:
    def __init__(self, root: str | Path):
        self.root = Path(root)
        meta = self.root / "meta"
        info_path = meta / "info.json"
        if not info_path.is_file():
            raise DatasetError(f"{self.root}: no meta/info.json (is this a LeRobot dataset?)")
        self.info = json.loads(info_path.read_text())
        self.version = str(self.info.get("codebase_version", "v3.0"))
        self.fps = float(self.info.get("fps", 0))
        feats = self.info.get("features", {})
        for key in (STATE, ACTION):
            if key not in feats:
                raise DatasetError(f"{info_path}: feature {key!r} missing")
        self.state_dim = int(np.prod(feats[STATE]["shape"]))
        self.action_dim = int(np.prod(feats[ACTION]["shape"]))
        self.instructions = self._read_tasks(meta)
        self._read_frames()
        self.stats = self._read_stats(meta)

    # -- tasks -----------------------------------------------------------------------------

    def _read_tasks(self, meta: Path) -> list[str]:
        pairs: list[tuple[int, str]] = []
        if (meta / "tasks.parquet").is_file():
            t = pq.read_table(meta / "tasks.parquet")
            names = t.column_names
            text_col = next((c for c in ("task", "__index_level_0__") if c in names), None)
            if text_col is None or "task_index" not in names:
                raise DatasetError(f"{meta / 'tasks.parquet'}: needs task_index and task (or the pandas index) columns, has {names}")
            pairs = list(zip(t.column("task_index").to_pylist(), t.column(text_col).to_pylist()))
        elif (meta / "tasks.jsonl").is_file():
            for line in (meta / "tasks.jsonl").read_text().splitlines():
                if line.strip():
                    row = json.loads(line)
                    pairs.append((int(row["task_index"]), str(row["task"])))
        else:
            raise DatasetError(f"{meta}: neither tasks.parquet (v3.0) nor tasks.jsonl (v2.1)")
        pairs.sort()
        if [i for i, _ in pairs] != list(range(len(pairs))):
            raise DatasetError(f"{meta}: task indices {[i for i, _ in pairs]} are not 0..{len(pairs) - 1}")
        return [s for _, s in pairs]

    # -- frames ----------------------------------------------------------------------------

    def _data_files(self) -> list[Path]:
        data = self.root / "data"
        files = sorted(data.glob("chunk-*/file-*.parquet"))  # v3.0
        if not files:
            files = sorted(data.glob("chunk-*/episode_*.parquet"))  # v2.1
        if not files:
            raise DatasetError(f"{data}: no parquet files (data/chunk-*/file-*.parquet or episode_*.parquet)")
        return files

    def _read_frames(self) -> None:
        cols = [STATE, ACTION, "episode_index", "frame_index", "task_index"]
        tables = []
        for f in self._data_files():
            t = pq.read_table(f, columns=cols)
            tables.append(t)
        t = pa.concat_tables(tables)
        states = _fixed_list(t.column(STATE), self.state_dim, STATE)
        actions = _fixed_list(t.column(ACTION), self.action_dim, ACTION)
        ep = t.column("episode_index").to_numpy().astype(np.int64)
        fr = t.column("frame_index").to_numpy().astype(np.int64)
        task = t.column("task_index").to_numpy().astype(np.int64)
        order = np.lexsort((fr, ep))
        self._order = order
        if not np.array_equal(order, np.arange(len(order))):
            states, actions, ep, fr, task = states[order], actions[order], ep[order], fr[order], task[order]
        self.states = np.ascontiguousarray(states)
        self.actions = np.ascontiguousarray(actions)
        self.episode_index, self.frame_index, self.task_index = ep, fr, task
        if len(ep) == 0:
            raise DatasetError(f"{self.root}: no frames")
        if task.min() < 0 or task.max() >= len(self.instructions):
            raise DatasetError(f"{self.root}: task_index outside 0..{len(self.instructions) - 1}")
        bounds = np.flatnonzero(np.diff(ep)) + 1
        starts = np.concatenate([[0], bounds])
        ends = np.concatenate([bounds, [len(ep)]])
        self.episodes = []
        for s, e in zip(starts.tolist(), ends.tolist()):
            if not np.array_equal(fr[s:e], np.arange(e - s)):
                raise DatasetError(f"{self.root}: episode {ep[s]} has frame indices that are not 0..{e - s - 1}")
            tasks = np.unique(task[s:e])
            if len(tasks) != 1:
                raise DatasetError(f"{self.root}: episode {ep[s]} changes task mid-episode")
            self.episodes.append(Episode(int(ep[s]), s, e, int(tasks[0])))

    @property
    def num_frames(self) -> int:
        return len(self.states)

    @property
    def image_shape(self) -> tuple[int, ...] | None:
        """[H, W, C] of the image feature, or None when the dataset has no images."""
        feat = self.info.get("features", {}).get(IMAGE)
        return tuple(int(v) for v in feat["shape"]) if feat and feat.get("dtype") == "image" else None

    def images(self) -> np.ndarray:
        """Every frame's image as [N, H, W, 3] uint8, in the rows of `states` (PNG decoded)."""
        import io

        from PIL import Image

        shape = self.image_shape
        if shape is None:
            raise DatasetError(f"{self.root}: no image feature {IMAGE!r}; record one with `tempo demos --images`")
        h, w, c = shape
        if c != 3:
            raise DatasetError(f"{self.root}: {IMAGE} has {c} channels, expected RGB (3)")
        out = np.empty((self.num_frames, h, w, 3), np.uint8)
        row = 0
        for f in self._data_files():
            col = pq.read_table(f, columns=[IMAGE]).column(IMAGE).combine_chunks()
            for cell in col.to_pylist():
                data = cell.get("bytes") if cell else None
                if data is None and cell and cell.get("path"):
                    data = (self.root / cell["path"]).read_bytes()
                if data is None:
                    raise DatasetError(f"{f}: image of row {row} has neither bytes nor a path")
                img = np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))
                if img.shape != (h, w, 3):
                    raise DatasetError(f"{f}: image of row {row} is {img.shape}, info.json says {(h, w, 3)}")
                out[row] = img
                row += 1
        if row != self.num_frames:
            raise DatasetError(f"{self.root}: {row} images for {self.num_frames} frames")
        return out[self._order]

    # -- stats -----------------------------------------------------------------------------

    def _read_stats(self, meta: Path) -> dict:
        """{feature: {mean, std, count}} from meta/stats.json (or episodes_stats.jsonl, pooled)."""
        out: dict[str, dict] = {}
        if (meta / "stats.json").is_file():
            raw = json.loads((meta / "stats.json").read_text())
            for key in (STATE, ACTION):
                if key in raw:
                    s = raw[key]
                    c = s.get("count", [self.num_frames])
                    out[key] = {"mean": s["mean"], "std": s["std"], "count": int(c[0] if isinstance(c, list) else c)}
        elif (meta / "episodes_stats.jsonl").is_file():
            per: dict[str, list[dict]] = {STATE: [], ACTION: []}
            for line in (meta / "episodes_stats.jsonl").read_text().splitlines():
                if line.strip():
                    st = json.loads(line)["stats"]
                    for key in per:
                        if key in st:
                            per[key].append(st[key])
            for key, lst in per.items():
                if lst:
                    out[key] = pool_stats(lst)
        for key, arr in ((STATE, self.states), (ACTION, self.actions)):
            if key not in out:  # fall back to computing them from the frames
                out[key] = {"mean": arr.mean(0).tolist(), "std": arr.std(0).tolist(), "count": len(arr)}
            dim = arr.shape[1]
            if len(out[key]["mean"]) != dim or len(out[key]["std"]) != dim:
                raise DatasetError(f"{meta}: stats of {key} have the wrong length (expected {dim})")
            if any(not math.isfinite(v) for v in list(out[key]["mean"]) + list(out[key]["std"])):
                raise DatasetError(f"{meta}: stats of {key} hold a non-finite value")
        return out


def unify_instructions(datasets: list[LeRobotDataset]) -> tuple[list[str], list[np.ndarray]]:
    """One instruction list for several datasets, and per dataset the map local -> global task index.

    If every dataset lists the same instructions in the same order, that is the list; otherwise
    the first dataset's order, then new instructions in order of appearance (remapped by string).
    """
    first = datasets[0].instructions
    if all(d.instructions == first for d in datasets):
        return list(first), [np.arange(len(first)) for _ in datasets]
    merged = list(first)
    for d in datasets[1:]:
        for s in d.instructions:
            if s not in merged:
                merged.append(s)
    maps = [np.asarray([merged.index(s) for s in d.instructions], np.int64) for d in datasets]
    return merged, maps
