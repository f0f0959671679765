"""openpi-style websocket peer for tempowam's interop tests.

tempowam's Rust client (``RemoteWam``, feature ``remote``) and server (``tempo serve``) must
interoperate with openpi's unmodified programs (``openpi_client`` and
``openpi.serving.websocket_policy_server``). This file plays both of them on the wire, as
``../shared/OPENPI.md`` (from the repository root) describes the protocol, so the Rust side can be
tested in both directions on loopback without installing openpi: a server with a scripted policy,
and a client.

Server (openpi-style, scripted policy)::

    .venv/bin/python python/openpi_peer.py serve --host 127.0.0.1 --port 0 --horizon 8 --action-dim 3 \
        [--api-key KEY] [--metadata '{"reset_pose": [0.0, 1.0]}'] [--log-requests]

  prints ``PORT <n>`` (the bound port) on stdout once it listens, then serves until SIGTERM / SIGINT
  (open connections are closed with 1001, exit status 0). Any path upgrades; ``GET /healthz`` answers
  200 ``OK\\n`` (text/plain, no key needed); any other plain GET gets websockets' 426. With
  ``--api-key`` the upgrade is refused with 401 unless the request carries
  ``Authorization: Api-Key <KEY>`` (openpi's server does not check; ours does, to test clients).
  After the upgrade it sends the metadata map (empty by default), then answers each request map with::

      {"actions": float32 [H, D], "policy_timing": {"infer_ms": f64},
       "server_timing": {"infer_ms": f64, "prev_total_ms": f64 (from the second response on)}}

  where ``actions[i][j] = float32(f64(state[j % S]) + 0.001 * i + 0.0001 * j)`` (sums in float64, in
  that order; ``state`` is the request's ``state`` value, an msgpack-numpy ndarray of S >= 1 numbers,
  read as float32). A request without ``state``, with a ``state`` that is not an ndarray (for example a
  str-keyed ``"__ndarray__"`` map, which stays a dict) or with ``prompt == "fail"`` raises inside the
  policy: the server sends the traceback as a text frame and closes with 1011, reason
  "Internal server error. Traceback included in previous frame.", as openpi's server does.
  ``--log-requests`` writes one JSON line per request to stderr (each key's dtype and shape, or its
  type), for debugging a client.

Client (openpi-style)::

    .venv/bin/python python/openpi_peer.py client --url ws://127.0.0.1:8000 --state 0.1,0.2 \
        --prompt "pick up the cube" [--api-key KEY] [--calls N] \
        [--image-key observation/image --image-shape 3,8,8] [--timeout 10]

  prints ``{"metadata": {...}}``, then per call sends ``{"state": f32 [S], "prompt": str}`` (plus a
  uint8 image, ``arange(n) % 256`` in C order, under ``--image-key``) and prints
  ``{"actions": [[...]], "keys": [sorted response keys], "server_timing": {...},
  "policy_timing": {...}}`` (``policy_timing`` only when present), one JSON line each. Exit status:
  0 success; 3 the server sent a text (error) frame, printed as ``{"error": text}``; 4 the upgrade
  was refused (``{"error": ..., "status": <HTTP status>}``); 5 any other connection failure
  (refused, closed, timed out: ``{"error": ...}``).

Only the standard library, ``websockets``, ``msgpack`` and ``numpy`` (python/requirements.txt).
``packb`` / ``unpackb`` are openpi_client's ``msgpack_numpy``: ndarrays as the bin-keyed map
``{b"__ndarray__": True, b"data": bytes, b"dtype": dtype.str, b"shape": [...]}``, numpy scalars as
``{b"__npgeneric__": True, b"data": value, b"dtype": dtype.str}``. Tests: python/tests/.
"""

from __future__ import annotations

import argparse
import asyncio
import hmac
import http
import json
import logging
import signal
import sys
import time
import traceback
from typing import Any

import msgpack
import numpy as np

# --------------------------------------------------------------------------- msgpack-numpy


def pack_array(obj: Any) -> Any:
    """msgpack ``default`` hook, as openpi_client.msgpack_numpy.pack_array."""
    if isinstance(obj, (np.ndarray, np.generic)) and obj.dtype.kind in ("V", "O", "c"):
        raise ValueError(f"Unsupported dtype: {obj.dtype}")
    if isinstance(obj, np.ndarray):
        return {
            b"__ndarray__": True,
            b"data": obj.tobytes(),  # C order, whatever the array's layout
            b"dtype": obj.dtype.str,
            b"shape": obj.shape,
        }
    if isinstance(obj, np.generic):
        return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
    return obj


def unpack_array(obj: dict) -> Any:
    """msgpack ``object_hook``: only a map with the *bin* key ``__ndarray__`` becomes an array."""
    if b"__ndarray__" in obj:
        return np.ndarray(buffer=obj[b"data"], dtype=np.dtype(obj[b"dtype"]), shape=obj[b"shape"])
    if b"__npgeneric__" in obj:
        return np.dtype(obj[b"dtype"]).type(obj[b"data"])
    return obj


def packb(obj: Any) -> bytes:
    return msgpack.packb(obj, default=pack_array, use_bin_type=True)


def unpackb(data: bytes) -> Any:
    return msgpack.unpackb(data, object_hook=unpack_array)


def to_jsonable(obj: Any) -> Any:
    """Arrays to nested lists (float arrays as Python floats), for the client's JSON lines."""
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind == "f":
            return obj.astype(np.float64).tolist()
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, dict):
        return {(k.decode("utf-8", "replace") if isinstance(k, bytes) else str(k)): to_jsonable(v)
                for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, bytes):
        return obj.hex()
    return obj


# --------------------------------------------------------------------------- scripted policy


def scripted_actions(state: Any, horizon: int, action_dim: int) -> np.ndarray:
    """``actions[i][j] = float32(f64(state[j % S]) + 0.001 * i + 0.0001 * j)``, shape [H, D]."""
    if not isinstance(state, np.ndarray):
        raise TypeError(f"'state' is a {type(state).__name__}, not an msgpack-numpy ndarray: {state!r:.200}")
    s = np.asarray(state, dtype=np.float32).reshape(-1).astype(np.float64)
    if s.size == 0:
        raise ValueError("'state' is empty")
    i = np.arange(horizon, dtype=np.float64)[:, None]
    j = np.arange(action_dim, dtype=np.int64)[None, :]
    return ((s[j % s.size] + 0.001 * i) + 0.0001 * j).astype(np.float32)


class ScriptedPolicy:
    def __init__(self, horizon: int, action_dim: int) -> None:
        self.horizon = horizon
        self.action_dim = action_dim

    def infer(self, obs: dict) -> dict:
        start = time.monotonic()
        if not isinstance(obs, dict):
            raise TypeError(f"request is a {type(obs).__name__}, not a map")
        if obs.get("prompt") == "fail":
            raise RuntimeError("scripted failure: prompt == 'fail'")
        if "state" not in obs:
            raise KeyError(f"request has no 'state' key (keys: {sorted(map(str, obs))})")
        actions = scripted_actions(obs["state"], self.horizon, self.action_dim)
        return {"actions": actions, "policy_timing": {"infer_ms": (time.monotonic() - start) * 1000}}


def describe_request(obs: Any) -> Any:
    if isinstance(obs, np.ndarray):
        return {"dtype": obs.dtype.str, "shape": list(obs.shape)}
    if isinstance(obs, dict):
        return {str(k): describe_request(v) for k, v in obs.items()}
    if isinstance(obs, str):
        return {"str": obs}
    return {"type": type(obs).__name__}


# --------------------------------------------------------------------------- server

ERROR_REASON = "Internal server error. Traceback included in previous frame."


async def serve(args: argparse.Namespace) -> int:
    from websockets.asyncio.server import serve as ws_serve
    from websockets.exceptions import ConnectionClosed
    from websockets.frames import CloseCode

    policy = ScriptedPolicy(args.horizon, args.action_dim)
    metadata = json.loads(args.metadata) if args.metadata else {}
    if not isinstance(metadata, dict):
        raise SystemExit("--metadata must be a JSON object")
    expected_auth = f"Api-Key {args.api_key}" if args.api_key else None

    def process_request(connection, request):
        if request.path == "/healthz":
            return connection.respond(http.HTTPStatus.OK, "OK\n")
        if expected_auth is not None:
            got = request.headers.get("Authorization", "")
            if not hmac.compare_digest(got.encode(), expected_auth.encode()):
                return connection.respond(http.HTTPStatus.UNAUTHORIZED, "Unauthorized\n")
        return None  # websockets upgrades, or answers 426 to a plain GET

    async def handler(ws) -> None:
        # As openpi's WebsocketPolicyServer._handler: metadata first, then lock-step;
        # inference runs synchronously inside the event loop.
        await ws.send(packb(metadata))
        prev_total = None
        while True:
            try:
                start = time.monotonic()
                obs = unpackb(await ws.recv())
                if args.log_requests:
                    print(json.dumps({"request": describe_request(obs)}), file=sys.stderr, flush=True)
                infer_start = time.monotonic()
                action = policy.infer(obs)
                infer_s = time.monotonic() - infer_start
                action["server_timing"] = {"infer_ms": infer_s * 1000}
                if prev_total is not None:
                    action["server_timing"]["prev_total_ms"] = prev_total * 1000
                await ws.send(packb(action))
                prev_total = time.monotonic() - start
            except ConnectionClosed:
                break
            except Exception:
                tb = traceback.format_exc()
                await ws.send(tb)
                await ws.close(code=CloseCode.INTERNAL_ERROR, reason=ERROR_REASON)
                # openpi re-raises here (websockets then logs it); the wire is the same.
                logging.getLogger("openpi_peer").warning("policy error, sent as text frame + 1011:\n%s", tb)
                break

    stop = asyncio.get_running_loop().create_future()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, lambda: stop.done() or stop.set_result(None))

    async with ws_serve(handler, args.host, args.port, compression=None, max_size=None,
                        process_request=process_request) as server:
        port = server.sockets[0].getsockname()[1]
        print(f"PORT {port}", flush=True)
        await stop
        server.close()  # closes open connections with 1001 (going away)
        await server.wait_closed()
    return 0


# --------------------------------------------------------------------------- client


def emit(obj: dict) -> None:
    print(json.dumps(obj), flush=True)


def run_client(args: argparse.Namespace) -> int:
    from websockets.exceptions import ConnectionClosed, InvalidHandshake, InvalidStatus
    from websockets.sync.client import connect

    url = args.url if args.url.startswith("ws") else f"ws://{args.url}"
    state = np.array([float(x) for x in args.state.split(",") if x.strip()], dtype=np.float32)
    image = None
    if args.image_key:
        shape = tuple(int(x) for x in args.image_shape.split(","))
        image = (np.arange(int(np.prod(shape)), dtype=np.int64) % 256).astype(np.uint8).reshape(shape)
    headers = {"Authorization": f"Api-Key {args.api_key}"} if args.api_key else None

    try:
        ws = connect(url, compression=None, max_size=None, additional_headers=headers,
                     open_timeout=args.timeout, close_timeout=args.timeout)
    except InvalidStatus as e:
        status = e.response.status_code
        emit({"error": f"server rejected the WebSocket upgrade: HTTP {status}", "status": status})
        return 4
    except (OSError, TimeoutError, InvalidHandshake) as e:
        emit({"error": f"cannot connect to {url}: {type(e).__name__}: {e}"})
        return 5

    with ws:
        try:
            first = ws.recv(timeout=args.timeout)
            if isinstance(first, str):
                emit({"error": first})
                return 3
            emit({"metadata": to_jsonable(unpackb(first))})
            for _ in range(args.calls):
                obs: dict = {"state": state, "prompt": args.prompt}
                if image is not None:
                    obs[args.image_key] = image
                ws.send(packb(obs))
                reply = ws.recv(timeout=args.timeout)
                if isinstance(reply, str):  # openpi_client raises on a text frame: server error
                    emit({"error": reply})
                    return 3
                resp = unpackb(reply)
                line = {
                    "actions": to_jsonable(resp.get("actions")),
                    "keys": sorted(map(str, resp)),
                    "server_timing": to_jsonable(resp.get("server_timing")),
                }
                if "policy_timing" in resp:
                    line["policy_timing"] = to_jsonable(resp["policy_timing"])
                emit(line)
        except (ConnectionClosed, OSError, TimeoutError) as e:
            emit({"error": f"connection to {url} failed: {type(e).__name__}: {e}"})
            return 5
    return 0


# --------------------------------------------------------------------------- CLI


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)

    s = sub.add_parser("serve", help="openpi-style server with a scripted policy")
    s.add_argument("--host", default="127.0.0.1")
    s.add_argument("--port", type=int, default=0, help="0: any free port (printed as PORT <n>)")
    s.add_argument("--horizon", type=int, required=True)
    s.add_argument("--action-dim", type=int, required=True)
    s.add_argument("--api-key", default=None, help="require 'Authorization: Api-Key KEY' (401 otherwise)")
    s.add_argument("--metadata", default=None, help="JSON object sent as the metadata frame (default {})")
    s.add_argument("--log-requests", action="store_true", help="one JSON line per request on stderr")

    c = sub.add_parser("client", help="openpi-style client")
    c.add_argument("--url", required=True)
    c.add_argument("--state", required=True, help="comma-separated floats, sent as float32")
    c.add_argument("--prompt", required=True)
    c.add_argument("--api-key", default=None)
    c.add_argument("--calls", type=int, default=1)
    c.add_argument("--image-key", default=None)
    c.add_argument("--image-shape", default="3,8,8")
    c.add_argument("--timeout", type=float, default=10.0, help="open and per-frame timeout, seconds")

    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, stream=sys.stderr, format="%(name)s: %(message)s")
    if args.cmd == "serve":
        if args.horizon < 1 or args.action_dim < 1:
            p.error("--horizon and --action-dim must be >= 1")
        return asyncio.run(serve(args))
    return run_client(args)


if __name__ == "__main__":
    sys.exit(main())
