"""A World Action Model written in Python, run under TempoWAM on a TempoBench task.

``ReachWam`` plans a straight line from the gripper to the marker of TempoBench's ``reach`` task
(state[0:3] is the tool point, state[13:16] the marker): a chunk of 32 actions, clipped to the
action range, as a WAM would return it. The trained progress monitor runs its own encoder on each
observation (``source="own"``), so it works beside a backbone that has no features of its own; its
calibration file gives ``kappa_task``. The episodes run in Rust; the GIL is taken only for
``infer``.

Run from the repository root after ``./scripts/setup.sh``::

    .venv/bin/python python/examples/python_wam.py [EPISODES] [TASK] [SETTING]

It prints one line per episode and a summary per scheme, TempoWAM beside fixed-24 on the same
seeds (``pandas.DataFrame([r.to_dict() for r in reports])`` makes a table of them).
"""

from __future__ import annotations

import sys

import gymnasium
import numpy as np

import tempowam

STEP_M = 0.012  # metres per unit of dx, dy, dz (TempoBench's action scale)


class ReachWam:
    """Straight-line chunks toward the marker; the gripper stays open."""

    spec = tempowam.ModelSpec("python-reach", action_dim=5, horizon=32, execution_horizon=24)

    def infer(self, obs: tempowam.Observation) -> np.ndarray:
        state = np.asarray(obs)
        tool, goal = state[0:3].astype(np.float64), state[13:16].astype(np.float64)
        chunk = np.zeros((32, 5), np.float32)
        for i in range(32):
            move = np.clip((goal - tool) / STEP_M, -1.0, 1.0)
            chunk[i, :3] = move
            chunk[i, 4] = 1.0
            tool = tool + move * STEP_M
        return chunk


def main(argv: list[str]) -> int:
    episodes = int(argv[0]) if argv else 3
    task = argv[1] if len(argv) > 1 else "reach"
    setting = argv[2] if len(argv) > 2 else "clean"
    env = gymnasium.make(f"tempowam/{task}-v0", setting=setting)
    monitor = tempowam.RpmMonitor("monitors/rpm-fastwam-s2", runtime="ort", source="own")
    schemes = {
        "tempowam": tempowam.tempowam(monitor, "monitors/rpm-fastwam-s2/calibration.json"),
        "fixed-24": tempowam.fixed(24),
    }
    for name, scheme in schemes.items():
        executor = tempowam.Executor(ReachWam(), scheme)
        reports = executor.run_episodes(env, list(range(episodes)))
        for r in reports:
            print(f"{name:9} seed {r.seed}: success={r.success} steps={r.steps} calls={r.calls} replans={r.replans}")
        solved = sum(r.success for r in reports)
        calls = sum(r.calls for r in reports) / episodes
        print(f"{name:9} solved {solved}/{episodes}, {calls:.1f} model calls per episode")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
