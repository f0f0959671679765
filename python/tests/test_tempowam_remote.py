"""Remote models by URL (``Model.remote``) against the openpi-style peer (python/openpi_peer.py)
on loopback: its scripted actions through ``infer``, an episode on TempoBench, and a refused
connection as a ``RemoteError``. Loopback (127.0.0.1) only, port 0, every wait bounded.
"""

from __future__ import annotations

import selectors
import signal
import socket
import subprocess
import sys
from pathlib import Path

import gymnasium
import numpy as np
import pytest

import tempowam as tw

PEER = Path(__file__).resolve().parents[1] / "openpi_peer.py"
TIMEOUT = 10.0


@pytest.fixture(scope="module")
def peer_url():
    cmd = [sys.executable, str(PEER), "serve", "--host", "127.0.0.1", "--port", "0", "--horizon", "8", "--action-dim", "5"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        sel = selectors.DefaultSelector()
        sel.register(proc.stdout, selectors.EVENT_READ)
        assert sel.select(TIMEOUT), "the peer did not print its port in time"
        line = proc.stdout.readline()
        assert line.startswith("PORT "), line
        yield f"ws://127.0.0.1:{int(line.split()[1])}"
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=TIMEOUT)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=TIMEOUT)
        proc.stdout.close()


def test_a_remote_model_by_url(peer_url):
    model = tw.Model.remote(peer_url, horizon=8, action_dim=5, execution_horizon=4, call_timeout_ms=5000)
    spec = model.spec
    assert (spec.action_dim, spec.horizon, spec.execution_horizon) == (5, 8, 4)
    state = np.arange(16, dtype=np.float32) / 10
    actions = model.infer(state, instruction="reach")["actions"]
    i, j = np.meshgrid(np.arange(8), np.arange(5), indexing="ij")
    expected = (state[j].astype(np.float64) + 0.001 * i + 0.0001 * j).astype(np.float32)
    np.testing.assert_array_equal(actions, expected)
    r = tw.Executor(model, tw.fixed()).run_episode(gymnasium.make("tempowam/reach-v0"), 0)
    assert (r.steps, r.calls, r.stop) == (80, 20, "step_limit")


def test_a_refused_connection_is_a_remote_error():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(tw.RemoteError) as e:
        tw.Model.remote(f"ws://127.0.0.1:{port}", horizon=8, action_dim=5, connect_timeout_ms=2000,
                        reconnect={"max_attempts": 1})
    assert e.value.kind == "remote" and f"127.0.0.1:{port}" in str(e.value)


def test_remote_options_are_checked():
    with pytest.raises(tw.ConfigError, match="unknown field `timeout_ms`"):
        tw.Model.remote("ws://127.0.0.1:9", timeout_ms=5)
