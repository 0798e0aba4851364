"""read_log against MCAP files written with the reference mcap writer."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import quadrs

mcap_writer = pytest.importorskip("mcap.writer")


def write_log(path: Path, n: int) -> None:
    with open(path, "wb") as f:
        w = mcap_writer.Writer(f)
        w.start()
        sid = w.register_schema(name="quadd.State", encoding="jsonschema", data=b'{"type":"object"}')
        cid = w.register_channel(topic="/truth/state", message_encoding="json", schema_id=sid)
        pid = w.register_channel(topic="/pose", message_encoding="json", schema_id=sid)
        cmd = w.register_channel(topic="/control/command", message_encoding="json", schema_id=sid)
        for i in range(n):
            t = i * 0.005
            ns = int(t * 1e9)
            state = {"t": t, **{k: float(i + j) for j, k in enumerate(quadrs.STATE_NAMES)}}
            w.add_message(cid, log_time=ns, publish_time=ns, data=json.dumps(state).encode())
            pose = {"timestamp": {"sec": 0, "nsec": ns}, "frame_id": "ned",
                    "pose": {"position": {"x": t, "y": 0.0, "z": -1.0}, "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}}
            w.add_message(pid, log_time=ns, publish_time=ns, data=json.dumps(pose).encode())
            c = {"t": t, "mode": 1 + (i % 2), "u": 7.8, "mx": 0.0, "my": 0.0, "mz": 0.0, "omega": [1.0, 2.0, 3.0, float(i)]}
            w.add_message(cmd, log_time=ns, publish_time=ns, data=json.dumps(c).encode())
        w.finish()


def test_read_log_columns_and_shapes(tmp_path: Path) -> None:
    p = tmp_path / "x.mcap"
    write_log(p, 50)
    log = quadrs.read_log(p)
    assert set(log) == {"/truth/state", "/pose", "/control/command"}
    s = log["/truth/state"]
    assert s["t"].shape == (50,)
    np.testing.assert_allclose(s["x"], np.arange(50.0))
    np.testing.assert_allclose(s["r"], np.arange(50.0) + 11)
    c = log["/control/command"]
    assert c["omega"].shape == (50, 4)
    np.testing.assert_allclose(c["omega"][:, 3], np.arange(50.0))
    np.testing.assert_array_equal(c["mode"], 1 + np.arange(50) % 2)
    assert log["/pose"]["pose.position.x"][10] == pytest.approx(0.05)
    assert log["/pose"]["frame_id"][0] == "ned"


def test_read_log_topic_filter(tmp_path: Path) -> None:
    p = tmp_path / "x.mcap"
    write_log(p, 5)
    assert set(quadrs.read_log(p, topics=["/pose"])) == {"/pose"}


def test_read_log_errors(tmp_path: Path) -> None:
    with pytest.raises(quadrs.QuadrsError, match="not found"):
        quadrs.read_log(tmp_path / "missing.mcap")
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"this is not an mcap file at all")
    with pytest.raises(quadrs.QuadrsError, match="not a readable MCAP"):
        quadrs.read_log(bad)


def test_read_log_decodes_compressed_images_and_keeps_ragged_records(tmp_path: Path) -> None:
    import base64

    p = tmp_path / "img.mcap"
    payloads = [bytes(range(i, i + 7)) for i in range(3)]
    with open(p, "wb") as f:
        w = mcap_writer.Writer(f)
        w.start()
        img = w.register_schema(name="foxglove.CompressedImage", encoding="jsonschema", data=b'{"type":"object"}')
        det = w.register_schema(name="quadd.Detection", encoding="jsonschema", data=b'{"type":"object"}')
        ic = w.register_channel(topic="/camera/image", message_encoding="json", schema_id=img)
        dc = w.register_channel(topic="/vision/detection", message_encoding="json", schema_id=det)
        for i, b in enumerate(payloads):
            m = {"timestamp": {"sec": i, "nsec": 0}, "frame_id": "camera", "format": "png", "data": base64.b64encode(b).decode()}
            w.add_message(ic, log_time=i, publish_time=i, data=json.dumps(m).encode())
            markers = [{"id": k, "corners": [[1.0, 2.0]] * 4} for k in range(i)]
            w.add_message(dc, log_time=i, publish_time=i, data=json.dumps({"t": float(i), "markers": markers}).encode())
        w.finish()
    log = quadrs.read_log(p)
    assert list(log["/camera/image"]["data"]) == payloads
    m = log["/vision/detection"]["markers"]
    assert m.shape == (3,) and [len(x) for x in m] == [0, 1, 2]
    assert m[2][1]["id"] == 1
