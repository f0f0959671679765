"""Tests of python/openpi_peer.py: msgpack-numpy bytes, and its client and server on loopback.

Run from the repository root: ``.venv/bin/python -m pytest python/tests -q``. Loopback (127.0.0.1)
only, port 0, every wait bounded.
"""

from __future__ import annotations

import http.client
import json
import os
import selectors
import signal
import subprocess
import sys
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

PYTHON_DIR = Path(__file__).resolve().parents[1]
PEER = PYTHON_DIR / "openpi_peer.py"
sys.path.insert(0, str(PYTHON_DIR))
import openpi_peer as peer  # noqa: E402

TIMEOUT = 10.0  # seconds, the bound on every wait
ERROR_REASON = "Internal server error. Traceback included in previous frame."
# OPENPI.md: {"state": np.array([1, 2], np.float32)}
STATE_HEX = (
    "81a5737461746584c40b5f5f6e6461727261795f5fc3c40464617461c4080000803f00000040"
    "c4056474797065a33c6634c40573686170659102"
)


# --------------------------------------------------------------------------- helpers


class Server:
    def __init__(self, proc: subprocess.Popen, port: int, log: Path) -> None:
        self.proc, self.port, self.log = proc, port, log
        self.url = f"ws://127.0.0.1:{port}"

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=TIMEOUT)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=TIMEOUT)
        self.proc.stdout.close()
        return self.proc.returncode


def start_server(log: Path, *extra: str, horizon: int = 4, action_dim: int = 3) -> Server:
    cmd = [sys.executable, str(PEER), "serve", "--host", "127.0.0.1", "--port", "0",
           "--horizon", str(horizon), "--action-dim", str(action_dim), *extra]
    with open(log, "wb") as err:
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err)
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    deadline = time.monotonic() + TIMEOUT
    buf = b""
    try:
        while b"\n" not in buf:
            left = deadline - time.monotonic()
            if left <= 0 or proc.poll() is not None:
                break
            if sel.select(timeout=left):
                chunk = os.read(proc.stdout.fileno(), 4096)
                if not chunk:
                    break
                buf += chunk
    finally:
        sel.close()
    line = buf.decode().splitlines()[0] if buf else ""
    if not line.startswith("PORT "):
        proc.kill()
        proc.wait(timeout=TIMEOUT)
        raise AssertionError(f"no PORT line from the server (got {buf!r}); stderr: {log.read_text()}")
    return Server(proc, int(line.split()[1]), log)


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    s = start_server(tmp_path_factory.mktemp("srv") / "stderr.txt")
    yield s
    s.stop()


@pytest.fixture(scope="module")
def keyed_server(tmp_path_factory):
    s = start_server(tmp_path_factory.mktemp("srv") / "stderr.txt", "--api-key", "s3cret",
                     "--metadata", '{"reset_pose": [0.5, 1.5]}', horizon=2, action_dim=2)
    yield s
    s.stop()


def run_client(url: str, *extra: str) -> tuple[int, list[dict]]:
    cmd = [sys.executable, str(PEER), "client", "--url", url, "--timeout", str(TIMEOUT), *extra]
    out = subprocess.run(cmd, capture_output=True, timeout=3 * TIMEOUT, text=True)
    return out.returncode, [json.loads(line) for line in out.stdout.splitlines() if line.strip()]


def expected_actions(state, horizon: int, action_dim: int) -> np.ndarray:
    s = np.asarray(state, np.float32).astype(np.float64)
    return np.array([[np.float32(s[j % len(s)] + 0.001 * i + 0.0001 * j) for j in range(action_dim)]
                     for i in range(horizon)], np.float32)


def http_get(port: int, path: str) -> tuple[int, str, bytes]:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=TIMEOUT)
    try:
        conn.request("GET", path)
        r = conn.getresponse()
        return r.status, r.getheader("Content-Type", ""), r.read()
    finally:
        conn.close()


# --------------------------------------------------------------------------- msgpack-numpy


def test_state_bytes_match_openpi_md():
    assert peer.packb({"state": np.array([1, 2], np.float32)}).hex() == STATE_HEX


def test_empty_metadata_is_0x80():
    assert peer.packb({}) == b"\x80"


@pytest.mark.parametrize("arr", [
    np.array([[1.5, -2.25], [3.0, 4.0]], np.float32),
    np.array([1.0, 1e-300, -0.0], np.float64),
    np.arange(24, dtype=np.uint8).reshape(2, 3, 4),
    np.array([-(2**62), 0, 7], np.int64),
    np.array([True, False, True]),
    np.array(3.5, np.float32),  # 0-d
    np.array(7, np.int64),  # 0-d
    np.arange(12, dtype=np.float32).reshape(3, 4).T,  # not C-contiguous: data in C order
])
def test_array_round_trip(arr):
    raw = msgpack.unpackb(peer.packb(arr), raw=False)
    assert set(raw) == {b"__ndarray__", b"data", b"dtype", b"shape"}  # bin keys
    assert raw[b"dtype"] == arr.dtype.str and raw[b"shape"] == list(arr.shape)
    assert raw[b"data"] == np.ascontiguousarray(arr).tobytes()
    back = peer.unpackb(peer.packb(arr))
    assert isinstance(back, np.ndarray) and back.dtype == arr.dtype and back.shape == arr.shape
    np.testing.assert_array_equal(back, arr)


def test_dtype_strings():
    for dt, s in [(np.float32, "<f4"), (np.float64, "<f8"), (np.uint8, "|u1"), (np.int64, "<i8"),
                  (np.bool_, "|b1")]:
        assert msgpack.unpackb(peer.packb(np.zeros(1, dt)))[b"dtype"] == s


def test_scalars():
    raw = msgpack.unpackb(peer.packb(np.float32(1.5)))
    assert raw == {b"__npgeneric__": True, b"data": 1.5, b"dtype": "<f4"}
    back = peer.unpackb(peer.packb(np.int64(-3)))
    assert isinstance(back, np.int64) and back == -3
    # float64 and str scalars go as plain msgpack float / str
    assert peer.packb(np.float64(2.5)) == msgpack.packb(2.5)
    assert peer.packb(np.str_("hi")) == msgpack.packb("hi")


def test_nested_maps_round_trip():
    obs = {
        "observation/state": np.array([0.1, 0.2], np.float32),
        "images": {"cam_high": np.zeros((3, 4, 5), np.uint8), "wrist": np.ones((4, 5, 3), np.uint8)},
        "prompt": "pick up the cube",
        "n": 3,
        "x": 0.5,
        "blob": b"\x00\x01",
        "list": [1, "a", np.array([1], np.int64)],
    }
    back = peer.unpackb(peer.packb(obs))
    assert set(back) == set(obs) and back["prompt"] == obs["prompt"]
    assert back["n"] == 3 and back["x"] == 0.5 and back["blob"] == b"\x00\x01"
    np.testing.assert_array_equal(back["observation/state"], obs["observation/state"])
    for k in ("cam_high", "wrist"):
        assert back["images"][k].dtype == np.uint8
        np.testing.assert_array_equal(back["images"][k], obs["images"][k])
    assert back["list"][:2] == [1, "a"] and isinstance(back["list"][2], np.ndarray)


def test_str_keyed_ndarray_map_stays_a_dict():
    wrong = msgpack.packb({"state": {"__ndarray__": True, "data": b"\x00\x00\x80\x3f",
                                     "dtype": "<f4", "shape": [1]}}, use_bin_type=True)
    back = peer.unpackb(wrong)
    assert isinstance(back["state"], dict) and back["state"]["__ndarray__"] is True


def test_scripted_policy_formula():
    a = peer.scripted_actions(np.array([0.1, 0.2, 0.3], np.float32), 5, 7)
    assert a.dtype == np.float32 and a.shape == (5, 7)
    np.testing.assert_array_equal(a, expected_actions([0.1, 0.2, 0.3], 5, 7))


# --------------------------------------------------------------------------- client <-> server


def test_peer_client_against_peer_server(server):
    rc, lines = run_client(server.url, "--state", "0.1,0.2", "--prompt", "pick", "--calls", "3",
                           "--image-key", "observation/image", "--image-shape", "3,8,8")
    assert rc == 0, lines
    assert lines[0] == {"metadata": {}} and len(lines) == 4
    want = expected_actions([0.1, 0.2], 4, 3)
    for n, line in enumerate(lines[1:]):
        assert line["keys"] == ["actions", "policy_timing", "server_timing"]
        assert np.array_equal(np.array(line["actions"], np.float32), want)
        assert line["actions"] == want.astype(np.float64).tolist()
        assert isinstance(line["policy_timing"]["infer_ms"], float)
        assert isinstance(line["server_timing"]["infer_ms"], float)
        if n == 0:
            assert "prev_total_ms" not in line["server_timing"]
        else:
            assert line["server_timing"]["prev_total_ms"] > 0


def test_frames_and_prev_total_ms(server):
    with connect(server.url + "/any/path", compression=None, max_size=None, open_timeout=TIMEOUT) as ws:
        assert ws.recv(timeout=TIMEOUT) == b"\x80"  # metadata frame first: the empty map, binary
        for n in range(2):
            ws.send(bytes.fromhex(STATE_HEX))
            reply = ws.recv(timeout=TIMEOUT)
            assert isinstance(reply, bytes)
            resp = peer.unpackb(reply)
            np.testing.assert_array_equal(resp["actions"], expected_actions([1, 2], 4, 3))
            assert resp["actions"].dtype == np.float32
            assert ("prev_total_ms" in resp["server_timing"]) == (n == 1)


def test_healthz_and_plain_get(server):
    status, ctype, body = http_get(server.port, "/healthz")
    assert status == 200 and body == b"OK\n" and ctype.startswith("text/plain")
    status, _, _ = http_get(server.port, "/")
    assert status == 426


def error_frames(url: str, request: bytes) -> tuple[str, int, str]:
    with connect(url, compression=None, max_size=None, open_timeout=TIMEOUT) as ws:
        ws.recv(timeout=TIMEOUT)
        ws.send(request)
        text = ws.recv(timeout=TIMEOUT)
        with pytest.raises(ConnectionClosed) as closed:
            ws.recv(timeout=TIMEOUT)
    rcvd = closed.value.rcvd
    return text, rcvd.code, rcvd.reason


@pytest.mark.parametrize("request_bytes,needle", [
    (peer.packb({"state": np.array([1.0], np.float32), "prompt": "fail"}), "scripted failure"),
    (peer.packb({"prompt": "no state"}), "no 'state' key"),
    (bytes.fromhex(STATE_HEX).replace(b"\xc4\x0b__ndarray__", b"\xab__ndarray__"), "not an msgpack-numpy"),
], ids=["prompt-fail", "no-state", "str-keyed-ndarray"])
def test_error_path_text_frame_then_1011(server, request_bytes, needle):
    text, code, reason = error_frames(server.url, request_bytes)
    assert isinstance(text, str) and text.startswith("Traceback") and needle in text
    assert code == 1011 and reason == ERROR_REASON


def test_peer_client_reports_server_error(server):
    rc, lines = run_client(server.url, "--state", "0.1", "--prompt", "fail")
    assert rc == 3 and lines[0] == {"metadata": {}}
    assert "Traceback" in lines[1]["error"] and "scripted failure" in lines[1]["error"]


def test_api_key(keyed_server):
    rc, lines = run_client(keyed_server.url, "--state", "1,2", "--prompt", "p", "--api-key", "s3cret")
    assert rc == 0, lines
    assert lines[0] == {"metadata": {"reset_pose": [0.5, 1.5]}}
    assert lines[1]["actions"] == expected_actions([1, 2], 2, 2).astype(np.float64).tolist()
    for extra in ([], ["--api-key", "wrong"]):
        rc, lines = run_client(keyed_server.url, "--state", "1,2", "--prompt", "p", *extra)
        assert rc == 4 and lines[0]["status"] == 401 and "401" in lines[0]["error"]
    # frame level
    with pytest.raises(InvalidStatus) as refused:
        connect(keyed_server.url, compression=None, open_timeout=TIMEOUT)
    assert refused.value.response.status_code == 401
    with connect(keyed_server.url, compression=None, open_timeout=TIMEOUT,
                 additional_headers={"Authorization": "Api-Key s3cret"}) as ws:
        assert peer.unpackb(ws.recv(timeout=TIMEOUT)) == {"reset_pose": [0.5, 1.5]}
    status, _, body = http_get(keyed_server.port, "/healthz")  # no key needed
    assert status == 200 and body == b"OK\n"


def test_client_connection_refused(tmp_path):
    s = start_server(tmp_path / "stderr.txt")
    url = s.url
    assert s.stop() == 0
    rc, lines = run_client(url, "--state", "1", "--prompt", "p")
    assert rc == 5 and "error" in lines[0]


def test_sigterm_closes_connections_with_1001(tmp_path):
    s = start_server(tmp_path / "stderr.txt")
    try:
        with connect(s.url, compression=None, open_timeout=TIMEOUT) as ws:
            ws.recv(timeout=TIMEOUT)
            s.proc.send_signal(signal.SIGTERM)
            with pytest.raises(ConnectionClosed) as closed:
                ws.recv(timeout=TIMEOUT)
        assert closed.value.rcvd.code == 1001
        assert s.proc.wait(timeout=TIMEOUT) == 0
    finally:
        s.stop()
