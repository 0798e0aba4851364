"""`quadd convert` against pymavlink (driven by tests/e2e/convert.rs).

    python tlog_check.py write FILE.tlog      # a tlog written with pymavlink's encoders
    python tlog_check.py check FILE.tlog FILE.mcap

`write` writes MAVLink 2 and MAVLink 1 packets from three systems (strings, arrays, extension
fields, NaN floats, negative integers) the way MAVProxy does (8-byte big-endian µs timestamp,
then the packet), with a run of garbage bytes in the middle. `check` reads the tlog back with
pymavlink's own tlog reader and the MCAP with the `mcap` package, and checks: message counts per
name equal; every field of every message equal (floats as float32, NaN as null); log time equal
to the tlog timestamp; every MCAP message valid against its channel's JSON Schema (jsonschema).
Prints one JSON line of counts; exits non-zero with the first difference.
"""

import json
import math
import os
import struct
import sys
from collections import Counter, defaultdict

os.environ["MAVLINK20"] = "1"  # pymavlink's v2.0 dialect (it parses MAVLink 1 frames too)

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v10 import ardupilotmega as v1  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as v2  # noqa: E402

GARBAGE = bytes((k * 37 + 11) % 256 for k in range(53))


class Sink:
    def write(self, _b):
        pass


def write(path):
    senders = {
        "v2_vehicle": v2.MAVLink(Sink(), srcSystem=1, srcComponent=1),
        "v2_gcs": v2.MAVLink(Sink(), srcSystem=255, srcComponent=190),
        "v1_other": v1.MAVLink(Sink(), srcSystem=42, srcComponent=7),
    }
    t_us = 1_734_000_000_000_000
    with open(path, "wb") as f:

        def put(sender, msg):
            nonlocal t_us
            t_us += 2_500
            f.write(struct.pack(">Q", t_us) + msg.pack(senders[sender]))

        nan = float("nan")
        for i in range(400):
            put("v2_vehicle", v2.MAVLink_attitude_message(
                i * 5, 0.01 * i, -0.02 * i, 3.0 - 0.01 * i, 0.1, nan if i % 7 == 0 else -0.2, 1e-7 * i))
            put("v2_vehicle", v2.MAVLink_local_position_ned_message(
                i * 5, 0.5 + 0.001 * i, -1.25, -1.5 + 0.003 * i, 0.0, -0.01, 0.2))
            if i % 4 == 0:
                put("v2_vehicle", v2.MAVLink_heartbeat_message(
                    v2.MAV_TYPE_QUADROTOR, v2.MAV_AUTOPILOT_ARDUPILOTMEGA, 209, 4 + i, v2.MAV_STATE_ACTIVE, 3))
                put("v2_gcs", v2.MAVLink_heartbeat_message(
                    v2.MAV_TYPE_GCS, v2.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
            if i % 10 == 0:
                put("v2_vehicle", v2.MAVLink_landing_target_message(
                    i * 1000, 0, v2.MAV_FRAME_LOCAL_NED, 0.01, -0.02, 1.5, 0.1, 0.1,
                    0.3, -0.4, 1.5, [1.0, 0.0, 0.0, 0.0], v2.LANDING_TARGET_TYPE_VISION_FIDUCIAL, 1))
                put("v2_vehicle", v2.MAVLink_statustext_message(
                    v2.MAV_SEVERITY_INFO, f"step {i}: all good".encode(), i, 0))
                put("v2_vehicle", v2.MAVLink_sys_status_message(
                    0x3F, 0x3F, 0x3F, 250, 12_600, -1, 87, 0, 3, 0, 0, 0, 0))
                put("v2_vehicle", v2.MAVLink_servo_output_raw_message(
                    i, 0, 1100 + i, 1200, 1300, 1400, 0, 0, 0, 0, 1500, 1600, 0, 0, 0, 0, 0, 1999))
            if i % 20 == 0:
                put("v1_other", v1.MAVLink_param_value_message(b"ATC_RAT_RLL_P", 0.135, 9, 900, i))
                put("v1_other", v1.MAVLink_gps_raw_int_message(
                    i * 1_000_000, 3, 473_977_420, 85_455_940, -12_000, 65535, 65535, 0, 0, 11))
                put("v2_gcs", v2.MAVLink_command_long_message(
                    1, 1, v2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1.0, 0, 0, 0, 0, 0, 0))
            if i == 200:
                f.write(GARBAGE)


def same(field, a, b):
    """pymavlink value a vs JSON value b."""
    if isinstance(a, float):
        if math.isnan(a) or math.isinf(a):
            return b is None
        return b is not None and struct.pack("<f", a) == struct.pack("<f", b)
    if isinstance(a, (list, tuple)):
        return isinstance(b, list) and len(a) == len(b) and all(same(field, x, y) for x, y in zip(a, b))
    if isinstance(a, bytes):
        a = a.split(b"\0")[0].decode("utf-8", "replace")
    return a == b


def check(tlog, mcap_path):
    import jsonschema
    from mcap.reader import make_reader

    ref = defaultdict(list)
    conn = mavutil.mavlink_connection(tlog, dialect="ardupilotmega", robust_parsing=True)
    while True:
        m = conn.recv_match()
        if m is None:
            break
        if m.get_type() == "BAD_DATA":
            continue
        ref[m.get_type()].append(m)

    got = defaultdict(list)
    validators = {}
    with open(mcap_path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema", channel.topic
            if channel.id not in validators:
                s = json.loads(schema.data)
                jsonschema.Draft202012Validator.check_schema(s)
                validators[channel.id] = jsonschema.Draft202012Validator(s)
            d = json.loads(message.data)
            validators[channel.id].validate(d)
            got[channel.topic].append((message.log_time, d))

    counts = {}
    for name, msgs in ref.items():
        out = got.get(f"/mavlink/{name}", [])
        assert len(out) == len(msgs), f"{name}: pymavlink {len(msgs)}, mcap {len(out)}"
        for m, (log_time, d) in zip(msgs, out):
            assert abs(log_time * 1e-9 - m._timestamp) < 1e-5, (name, log_time, m._timestamp)
            assert d["_sysid"] == m.get_srcSystem() and d["_compid"] == m.get_srcComponent(), (name, d)
            assert d["_seq"] == m.get_seq(), (name, d)
            for field in m.get_fieldnames():
                a = getattr(m, field)
                assert field in d, f"{name}.{field} missing: {d}"
                assert same(field, a, d[field]), f"{name}.{field}: pymavlink {a!r}, mcap {d[field]!r}"
        counts[name] = len(msgs)
    extra = set(got) - {f"/mavlink/{n}" for n in ref} - {"/pose"}
    assert not extra, f"topics pymavlink did not see: {extra}"
    # /pose: one per ATTITUDE of system 1 once its position is known (all but the first).
    n_att = len(ref["ATTITUDE"])
    assert len(got["/pose"]) == n_att - 1, (len(got["/pose"]), n_att)
    counts["/pose"] = len(got["/pose"])
    print(json.dumps(counts, sort_keys=True))


if __name__ == "__main__":
    if sys.argv[1] == "write":
        write(sys.argv[2])
    else:
        check(sys.argv[2], sys.argv[3])
