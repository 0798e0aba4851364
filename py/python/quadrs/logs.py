"""Reading quadd's MCAP logs into numpy (``quadrs.read_log``).

A quadd log is a standard MCAP file with JSON messages and JSON-Schema schemas (docs/log-topics.md), so
this needs only the ``mcap`` package, not project code.
"""

from __future__ import annotations

import base64
import json
import os
from collections import defaultdict
from typing import Any

import numpy as np

from ._quadrs import QuadrsError


class LogError(QuadrsError):
    """A log file could not be read."""


def _flatten(prefix: str, value: Any, out: dict[str, Any]) -> None:
    if isinstance(value, dict):
        for k, v in value.items():
            _flatten(f"{prefix}.{k}" if prefix else k, v, out)
    else:
        out[prefix] = value


def read_log(path: str | os.PathLike[str], topics: list[str] | None = None) -> dict[str, dict[str, np.ndarray]]:
    """Reads a quadd MCAP log: ``{topic: {field: ndarray}}``.

    Scalars become arrays of shape (N,), fixed-length lists (``gyro``, ``omega``) arrays of shape
    (N, k); nested objects (``/pose``) are flattened with dotted names (``pose.position.x``).
    Numbers are float64, booleans bool, strings object arrays; lists of records
    (``/vision/detection``'s ``markers``) are object arrays of shape (N,) holding the lists.
    ``/camera/image`` (``foxglove.CompressedImage``) has ``data`` decoded from base64 into
    ``bytes`` (``cv2.imdecode(np.frombuffer(d, np.uint8), 0)`` gives the frame). ``topics``
    restricts the read.
    """
    try:
        from mcap.reader import make_reader
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise LogError("reading logs needs the 'mcap' package: pip install mcap") from e
    p = os.fspath(path)
    if not os.path.exists(p):
        raise LogError(f"log file not found: {p}")
    columns: dict[str, dict[str, list[Any]]] = defaultdict(lambda: defaultdict(list))
    try:
        with open(p, "rb") as f:
            reader = make_reader(f)
            for schema, channel, message in reader.iter_messages(topics=topics):
                if channel.message_encoding != "json":
                    continue
                row: dict[str, Any] = {}
                _flatten("", json.loads(message.data), row)
                if schema is not None and schema.name == "foxglove.CompressedImage" and isinstance(row.get("data"), str):
                    row["data"] = base64.b64decode(row["data"])
                cols = columns[channel.topic]
                for k, v in row.items():
                    cols[k].append(v)
    except LogError:
        raise
    except Exception as e:  # the mcap reader raises several types for a damaged file
        raise LogError(f"{p}: not a readable MCAP log ({type(e).__name__}: {e})") from e
    out: dict[str, dict[str, np.ndarray]] = {}
    for topic, cols in columns.items():
        out[topic] = {}
        for k, vals in cols.items():
            first = vals[0]
            if isinstance(first, bool):
                out[topic][k] = np.asarray(vals, dtype=bool)
            elif isinstance(first, (int, float)) or (isinstance(first, list) and all(isinstance(v, (int, float)) for v in first)):
                try:
                    out[topic][k] = np.asarray(vals, dtype=np.float64)
                except ValueError:
                    out[topic][k] = _objects(vals)
            else:
                out[topic][k] = _objects(vals)
    return out


def _objects(vals: list[Any]) -> np.ndarray:
    """An object array of shape (N,) holding the values as they are (no ragged broadcasting)."""
    arr = np.empty(len(vals), dtype=object)
    for i, v in enumerate(vals):
        arr[i] = v
    return arr
