"""read_log on damaged quadd logs: a log cut short (SIGKILL, disk full) gives its readable prefix
and says so; a corrupted one (a flipped byte) raises LogCorruptedError, not a truncation.

The logs are real ones, written by ``target/release/quadd``; the damage is done to copies.
"""

from __future__ import annotations

import os
import signal
import struct
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

import quadrs

pytest.importorskip("mcap")

ROOT = Path(__file__).resolve().parents[2]
QUADD = ROOT / "target" / "release" / "quadd"
CHUNK_OPCODE = 0x06


def _quadd() -> Path:
    if not QUADD.exists():
        pytest.fail(f"{QUADD} is missing: build it first (make build)")
    return QUADD


def _records(data: bytes) -> list[tuple[int, int, int]]:
    """(opcode, offset, length) of each whole top-level record, walked from the MCAP framing."""
    out = []
    pos = 8
    while pos + 9 <= len(data):
        op = data[pos]
        (n,) = struct.unpack_from("<Q", data, pos + 1)
        if pos + 9 + n > len(data):
            break
        out.append((op, pos, n))
        pos += 9 + n
    return out


@pytest.fixture(scope="module")
def hover_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 3 s hover log with 4 KiB chunks (many chunks to cut between and inside)."""
    d = tmp_path_factory.mktemp("damage")
    cfg = d / "small-chunks.toml"
    cfg.write_text("[log]\nchunk_size_bytes = 4096\n")
    log = d / "hover.mcap"
    r = subprocess.run(
        [str(_quadd()), "--sim", "--scenario", "hover", "--duration", "3", "--config", str(cfg), "--log", str(log)],
        cwd=d, capture_output=True, text=True, timeout=300,
    )
    # 3 s is too short to hold the hover (exit 1, a failed mission); the log is complete either way.
    assert r.returncode in (0, 1), r.stderr
    return log


def _assert_prefix(part: dict, whole: dict) -> int:
    """Every topic of ``part`` holds the first rows of the same topic of ``whole``, exactly."""
    assert set(part) <= set(whole)
    rows = 0
    for topic, cols in part.items():
        assert set(cols) == set(whole[topic]), topic
        for k, v in cols.items():
            w = whole[topic][k]
            assert len(v) <= len(w), (topic, k)
            if v.dtype == object:
                assert list(v) == list(w[: len(v)]), (topic, k)
            else:
                np.testing.assert_array_equal(v, w[: len(v)], err_msg=f"{topic} {k}")
        rows += len(cols["t"]) if "t" in cols else 0
    return rows


def test_a_complete_log_is_not_truncated(hover_log: Path) -> None:
    log = quadrs.read_log(hover_log)
    assert isinstance(log, quadrs.LogData) and isinstance(log, dict)
    assert log.truncated is False
    assert log.valid_bytes == hover_log.stat().st_size
    # 3 s at 200 Hz: one command per tick.
    assert len(log["/control/command"]["t"]) == 600


def test_a_log_cut_anywhere_reads_its_prefix_and_says_so(hover_log: Path, tmp_path: Path) -> None:
    data = hover_log.read_bytes()
    whole = quadrs.read_log(hover_log)
    recs = _records(data)
    chunks = [(o, n) for op, o, n in recs if op == CHUNK_OPCODE]
    assert len(chunks) >= 10, "the fixture should have many chunks"
    # Cuts: inside the magic's neighbourhood, at record boundaries, inside chunk headers and
    # bodies, in the summary section, one byte short of the end.
    cuts = {9, 20, len(data) - 1, len(data) - 8, len(data) - 30}
    for o, n in chunks[1 : len(chunks) : max(1, len(chunks) // 6)]:
        cuts |= {o, o + 1, o + 9 + n // 2, o + 9 + n - 1}
    cuts |= {int(len(data) * f) for f in (0.1, 0.33, 0.5, 0.77, 0.95)}
    prev_rows = -1
    for cut in sorted(cuts):
        p = tmp_path / "cut.mcap"
        p.write_bytes(data[:cut])
        part = quadrs.read_log(p)
        assert part.truncated is True, cut
        assert part.valid_bytes <= cut
        rows = _assert_prefix(part, whole)
        assert rows >= prev_rows, f"a longer cut ({cut}) gave fewer rows"
        prev_rows = rows
    # A cut in the middle keeps part of the run, a cut one byte short of the end keeps it all.
    p.write_bytes(data[: len(data) // 2])
    n_half = len(quadrs.read_log(p).get("/control/command", {"t": []})["t"])
    assert 0 < n_half < 600
    p.write_bytes(data[:-1])
    assert len(quadrs.read_log(p)["/control/command"]["t"]) == 600


def test_a_sigkilled_realtime_run_reads_its_prefix(tmp_path: Path) -> None:
    cfg = tmp_path / "small-chunks.toml"
    cfg.write_text("[log]\nchunk_size_bytes = 4096\n")
    log = tmp_path / "killed.mcap"
    err = tmp_path / "stderr.txt"
    with err.open("w") as err_file:
        child = subprocess.Popen(
            [str(_quadd()), "--sim", "--realtime", "--quiet", "--scenario", "hover", "--duration", "60",
             "--config", str(cfg), "--log", str(log), "--instance", f"logdamage{os.getpid()}"],
            cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=err_file,
        )
    try:
        # Until several chunks are on disk (the file grows by closed chunks; the first camera
        # images fill the first ones) and 2 s (400 ticks) have been flown, at most 60 s.
        start = time.monotonic()
        deadline = start + 60
        while time.monotonic() < deadline and (
            not log.exists() or log.stat().st_size < 40_000 or time.monotonic() < start + 2
        ):
            assert child.poll() is None, err.read_text()
            time.sleep(0.1)
        assert log.stat().st_size >= 40_000, "the real-time run wrote too little"
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=30)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode == -signal.SIGKILL
    out = quadrs.read_log(log)
    assert out.truncated is True
    t = out["/control/command"]["t"]
    assert len(t) >= 20
    # One command per 5 ms tick from the first, none missing or repeated.
    np.testing.assert_allclose(np.diff(t), 0.005, atol=1e-9)
    assert len(out["/estimate/state"]["t"]) >= len(t) - 1


def test_a_flipped_byte_is_corruption_not_truncation(hover_log: Path, tmp_path: Path) -> None:
    data = hover_log.read_bytes()
    chunks = [(o, n) for op, o, n in _records(data) if op == CHUNK_OPCODE]
    p = tmp_path / "flipped.mcap"
    for o, n in (chunks[0], chunks[len(chunks) // 2], chunks[-1]):
        k = o + 9 + n - n // 3  # inside the chunk's compressed records
        bad = bytearray(data)
        bad[k] ^= 0x01
        for end in (len(bad), len(bad) // 2 if o + 9 + n < len(bad) // 2 else len(bad) - 10):
            p.write_bytes(bytes(bad[:end]))
            with pytest.raises(quadrs.LogCorruptedError, match="corrupted") as e:
                quadrs.read_log(p)
            assert isinstance(e.value, quadrs.LogError) and isinstance(e.value, ValueError)
            assert "cut short" not in str(e.value).replace("not merely cut short", "")
    # Not MCAP at all is neither truncation nor corruption.
    p.write_bytes(b"not a log")
    with pytest.raises(quadrs.LogError, match="not a readable MCAP") as e:
        quadrs.read_log(p)
    assert not isinstance(e.value, quadrs.LogCorruptedError)
