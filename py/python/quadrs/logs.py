"""Reading quadd's MCAP logs into numpy (``quadrs.read_log``).

A quadd log is a standard MCAP file with JSON messages and JSON-Schema schemas (docs/log-topics.md):
the messages are decoded with the ``mcap`` package. Before that, the log goes through the integrity
check ``quadd replay`` and ``quadd report`` run (``quadd_log::integrity``, via
``_quadrs._check_log``): a log cut short (the writer was SIGKILLed or the disk filled) is read up to
its last whole record and flagged ``truncated``; a corrupted one (a damaged chunk: one flipped byte)
raises :class:`LogCorruptedError`.
"""

from __future__ import annotations

import base64
import io
import json
import os
from collections import defaultdict
from typing import Any

import numpy as np

from ._quadrs import QuadrsError, _check_log


class LogError(QuadrsError):
    """A log file could not be read."""


class LogCorruptedError(LogError):
    """A log is corrupted: a complete record is damaged (a chunk's CRC, size or compression does
    not check out). A log that is merely cut short is not an error: see :class:`LogData`."""


class LogData(dict):  # type: ignore[type-arg]
    """What :func:`read_log` returns: a plain ``{topic: {field: ndarray}}`` dict with two attributes.

    ``truncated`` (bool): the log was cut short (the writer was SIGKILLed, lost power, or the disk
    filled); the arrays hold every message of its whole records, in order, and nothing after.
    ``valid_bytes`` (int): the length of that readable prefix [B] (the file's size when complete).
    """

    truncated: bool
    valid_bytes: int

    def __init__(self, data: dict[str, dict[str, np.ndarray]], truncated: bool, valid_bytes: int) -> None:
        super().__init__(data)
        self.truncated = truncated
        self.valid_bytes = valid_bytes


def _flatten(prefix: str, value: Any, out: dict[str, Any]) -> None:
    if isinstance(value, dict):
        for k, v in value.items():
            _flatten(f"{prefix}.{k}" if prefix else k, v, out)
    else:
        out[prefix] = value


def read_log(path: str | os.PathLike[str], topics: list[str] | None = None) -> LogData:
    """Reads a quadd MCAP log: ``{topic: {field: ndarray}}`` (a :class:`LogData`).

    Scalars become arrays of shape (N,), fixed-length lists (``gyro``, ``omega``) arrays of shape
    (N, k); nested objects (``/pose``) are flattened with dotted names (``pose.position.x``).
    Numbers are float64, booleans bool, strings object arrays; lists of records
    (``/vision/detection``'s ``markers``) are object arrays of shape (N,) holding the lists.
    ``/camera/image`` (``foxglove.CompressedImage``) has ``data`` decoded from base64 into
    ``bytes`` (``cv2.imdecode(np.frombuffer(d, np.uint8), 0)`` gives the frame). ``topics``
    restricts the read.

    A log cut short (SIGKILL, disk full) is read up to its last whole record and the result's
    ``truncated`` attribute is ``True``; a corrupted log raises :class:`LogCorruptedError`, any
    other unreadable file :class:`LogError`.
    """
    try:
        from mcap.records import Channel, Message, Schema
        from mcap.stream_reader import StreamReader
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise LogError("reading logs needs the 'mcap' package: pip install mcap") from e
    p = os.fspath(path)
    if not os.path.exists(p):
        raise LogError(f"log file not found: {p}")
    if not os.path.isfile(p):
        raise LogError(f"{p}: not a regular file: read_log reads MCAP log files")
    with open(p, "rb") as f:
        data = f.read()
    kind, valid_len, why = _check_log(data)
    if kind == "corrupted":
        raise LogCorruptedError(f"{p}: {why}")
    if kind == "not_mcap":
        raise LogError(f"{p}: not a readable MCAP log ({why})")
    truncated = kind == "truncated"
    wanted = None if topics is None else set(topics)
    columns: dict[str, dict[str, list[Any]]] = defaultdict(lambda: defaultdict(list))
    try:
        # The checked prefix, record by record, in file order (the recorder writes in time order).
        # A complete log ends with its footer; a truncated prefix ends after a whole record.
        stream = StreamReader(io.BytesIO(data[:valid_len]), skip_magic=False)
        schemas: dict[int, Any] = {}
        channels: dict[int, Any] = {}
        for record in _records(stream, truncated):
            if isinstance(record, Schema):
                schemas[record.id] = record
                continue
            if isinstance(record, Channel):
                channels[record.id] = record
                continue
            if not isinstance(record, Message):
                continue
            message = record
            channel = channels.get(message.channel_id)
            if channel is None:
                raise LogCorruptedError(f"{p}: a message on channel {message.channel_id}, which no record defines")
            if wanted is not None and channel.topic not in wanted:
                continue
            schema = schemas.get(channel.schema_id)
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
    return LogData(out, truncated=truncated, valid_bytes=valid_len)


def _records(stream: Any, truncated: bool) -> Any:
    """The records of the checked prefix: a truncated one ends (``EndOfFile``) after a whole record."""
    from mcap.exceptions import EndOfFile

    it = iter(stream.records)
    while True:
        try:
            yield next(it)
        except StopIteration:
            return
        except EndOfFile:
            if truncated:
                return
            raise


def _objects(vals: list[Any]) -> np.ndarray:
    """An object array of shape (N,) holding the values as they are (no ragged broadcasting)."""
    arr = np.empty(len(vals), dtype=object)
    for i, v in enumerate(vals):
        arr[i] = v
    return arr
