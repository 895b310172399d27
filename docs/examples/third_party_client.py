"""A client of the edgetrace model server written from docs/protocol.md alone: zenoh, msgpack and numpy,
no edgetrace code. It lists the models, inspects one, predicts one tap and a batch, exports the model,
and shows an error reply; each result is printed as one JSON line.

    python third_party_client.py --connect tcp/127.0.0.1:7447 --model contour --taxels taps.npy

``taps.npy`` holds one tap (254 values: dx of the 127 pins, then dy, in px) or k taps (k×254).
"""

from __future__ import annotations

import argparse
import json
import sys

import msgpack
import numpy as np
import zenoh

PREFIX = "edgetrace/@v1"  # "@v1" is a verbatim chunk: edgetrace/** would match nothing
EMPTY = msgpack.packb({"v": 1})  # the request of list, info, export and reset


class ServerError(Exception):
    """The server answered with an error reply {v, code, message, field}."""

    def __init__(self, key: str, error: dict) -> None:
        super().__init__(f"{key}: [{error['code']}] {error['message']} (field {error.get('field')})")
        self.code = error["code"]


def array(values: np.ndarray) -> dict:
    """A numpy array as the protocol's {dtype, shape, data}: little-endian C-order bytes."""
    values = np.ascontiguousarray(values, dtype="<f8")
    return {"dtype": "float64", "shape": list(values.shape), "data": values.tobytes()}


def numpy(value: dict) -> np.ndarray:
    """The protocol's {dtype, shape, data} as a numpy array."""
    dtype = np.dtype(value["dtype"]).newbyteorder("<")
    return np.frombuffer(value["data"], dtype=dtype).reshape(value["shape"])


def query(session: zenoh.Session, key: str, payload: bytes, timeout_s: float = 10.0) -> dict:
    """One request to an exact key: the decoded reply, or ServerError for an error reply."""
    replies = list(session.get(key, payload=payload, timeout=timeout_s))
    if not replies:
        raise ConnectionError(f"nobody serves {key}")
    reply = replies[0]
    if reply.ok is not None:
        return msgpack.unpackb(reply.ok.payload.to_bytes())
    if reply.err is None:
        raise ConnectionError(f"{key}: a reply with neither a result nor an error")
    raw = reply.err.payload.to_bytes()
    try:
        error = msgpack.unpackb(raw)
    except ValueError:  # zenoh's own error (a timeout): text, not msgpack
        raise ConnectionError(f"{key}: {raw.decode('utf-8', 'replace')}") from None
    raise ServerError(key, error)


def session_for(endpoint: str) -> zenoh.Session:
    """A zenoh client session on the router at ``endpoint`` (no multicast scouting)."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--connect", default="tcp/127.0.0.1:7447", help="router endpoint")
    parser.add_argument("--model", help="model name (default: the first model listed)")
    parser.add_argument("--taxels", required=True, help=".npy file: one tap (254) or k taps (k×254)")
    args = parser.parse_args(argv)
    taps = np.atleast_2d(np.load(args.taxels, allow_pickle=False))

    def show(what: str, value: object) -> None:
        print(json.dumps({"what": what, "value": value}), flush=True)

    with session_for(args.connect) as session:
        listed = query(session, f"{PREFIX}/models/list", EMPTY)
        show("list", [m["name"] for m in listed["models"]])
        name = args.model or listed["models"][0]["name"]
        model = f"{PREFIX}/model/{name}"

        info = query(session, f"{model}/info", EMPTY)
        show("info", {k: info[k] for k in ("name", "n_taps", "n_lines", "revision")})

        one = query(session, f"{model}/predict", msgpack.packb({"v": 1, "taxels": array(taps[0])}))
        show("predict", {k: one[k] for k in ("r_mm", "phi", "r_sd_mm", "revision")})

        batch = query(session, f"{model}/predict_batch", msgpack.packb({"v": 1, "taxels": array(taps)}))
        show("predict_batch", {k: numpy(batch[k]).tolist() for k in ("r_mm", "phi", "r_sd_mm")})

        exported = query(session, f"{model}/export", EMPTY)
        document = msgpack.unpackb(exported["document"])  # msgpack inside msgpack
        show("export", {"bytes": len(exported["document"]), "format": document["format"],
                        "taps": numpy(document["taxels"]).shape[0], "revision": document["revision"]})

        try:
            query(session, f"{PREFIX}/model/no-such-model/info", EMPTY)
        except ServerError as exc:
            show("error", {"code": exc.code, "text": str(exc)})
    return 0


if __name__ == "__main__":
    sys.exit(main())
