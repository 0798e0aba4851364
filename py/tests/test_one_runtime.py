"""One flight runtime: the daemon, Python and replay fly the same stack on the same stepper.

The same TOML and seed must give the daemon's landing exactly: the same rotor commands at
every tick (read from the daemon's MCAP log with the standard ``mcap`` reader), the same
touchdown bit for bit, and a replay of the log that reproduces every command — at 100, 200
and 400 Hz, with gusts and a 2 m hover height (the loop rate also sets the controller design's
sample period, so each rate flies its own gains).
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

import quadrs

ROOT = Path(__file__).resolve().parents[2]
QUADD = ROOT / "target" / "release" / "quadd"


def _quadd() -> Path:
    if not QUADD.exists():
        pytest.fail(f"{QUADD} is missing: build it first (make build)")
    return QUADD


def _commands(log: Path) -> dict[str, np.ndarray]:
    cols: dict[str, list] = {"t": [], "u": [], "m": [], "omega": [], "mode": []}
    with log.open("rb") as f:
        for _schema, _channel, message in make_reader(f).iter_messages(topics=["/control/command"]):
            d = json.loads(message.data)
            cols["t"].append(d["t"])
            cols["u"].append(d["u"])
            cols["m"].append([d["mx"], d["my"], d["mz"]])
            cols["omega"].append(d["omega"])
            cols["mode"].append(d["mode"])
    return {k: np.asarray(v) for k, v in cols.items()}


# A vehicle, camera and pad described only by docs/vehicle.md: the heavier X frame, a camera
# 10 cm ahead turned 90 degrees about its axis with its own intrinsics, a DICT_5X5_100 pad, and a
# truth 10 % heavier than the design; the pad's small marker sits at the camera's spot at
# touchdown (pad north 0.1 m), so the end of the descent keeps a fix.
USER_VEHICLE = """
[vehicle]
m = 1.4
l = 0.22
jx = 0.015
jy = 0.016
jz = 0.028
b = 5.5e-7
d = 1.1e-8
rotor_speed_min_rad_s = 900.0
rotor_speed_max_rad_s = 3300.0
motor_time_constant_s = 0.03
frame = "x"

[truth]
m = 1.54

[camera]
fx_px = 600.0
fy_px = 600.0
distortion = [-0.1, 0.0, 0.0, 0.0, 0.0]
mount_position_m = [0.1, 0.0, 0.05]
mount_rpy_rad = [0.0, 0.0, 1.5707963267948966]

[pad]
dictionary = "DICT_5X5_100"

[[pad.markers]]
id = 42
size_m = 0.3
north_m = 0.0
east_m = 0.3

[[pad.markers]]
id = 7
size_m = 0.08
north_m = 0.1
east_m = 0.0
"""


@pytest.mark.parametrize("rate_hz", [100, 200, 400, "user_vehicle"])
def test_daemon_python_and_replay_fly_identical_commands(tmp_path: Path, rate_hz: int | str) -> None:
    # GIVEN one configuration: a gusty landing from a 2 m hover at `rate_hz` (or the user's
    # own vehicle, camera and pad at 200 Hz),
    user = rate_hz == "user_vehicle"
    if user:
        rate_hz = 200
    physics_step = 0.0005 if rate_hz == 400 else 0.001
    config = tmp_path / "quadd.toml"
    config.write_text(
        f"[loop]\nrate_hz = {rate_hz}\nphysics_step_s = {physics_step}\n"
        "[sim]\nseed = 7\ngusts = true\n[mission]\nhover_height_m = 2.0\n"
        + (USER_VEHICLE if user else "")
    )
    log, summary = tmp_path / "run.mcap", tmp_path / "run.json"
    # WHEN the daemon flies it,
    run = subprocess.run(
        [str(_quadd()), "--sim", "--config", str(config), "--log", str(log), "--summary", str(summary),
         "--instance", f"pyeq{rate_hz}{'u' if user else ''}"],
        capture_output=True, text=True, timeout=600,
    )
    assert run.returncode == 0, run.stderr
    daemon = json.loads(summary.read_text())
    if user:
        # (the user's vehicle really flew: the daemon's design differs from the default's)
        default = quadrs.run_scenario("landing", config={"sim": {"seed": 7, "gusts": True},
                                                         "mission": {"hover_height_m": 2.0}})
        assert default.metrics["touchdown"]["x"] != daemon["touchdown"]["x"]
    # AND Python flies the same configuration,
    tr = quadrs.run_scenario("landing", config=config)
    # THEN both land, at the same touchdown, bit for bit,
    assert daemon["landed"] and tr.metrics["landed"]
    for k in ("x", "y", "speed"):
        assert daemon["touchdown"][k] == tr.metrics["touchdown"][k], k
    assert daemon["touchdown"]["error_m"] == tr.metrics["touchdown"]["error_m"]
    assert daemon["touchdown"]["error_m"] <= 0.05
    # AND every tick's command is the same: tick k's command is held over the physics steps
    # k*sub+1 .. (k+1)*sub of the trace (sample 0 is the state at t = 0).
    cmd = _commands(log)
    sub = round(1.0 / rate_hz / physics_step)
    ticks = len(cmd["t"])
    assert ticks == (len(tr.t) - 1) // sub
    np.testing.assert_array_equal(cmd["t"], tr.t[np.arange(ticks) * sub])
    held = np.arange(ticks) * sub + 1
    np.testing.assert_array_equal(cmd["u"], tr.u[held])
    np.testing.assert_array_equal(cmd["m"], tr.moments[held])
    np.testing.assert_array_equal(cmd["omega"], tr.omega[held])
    np.testing.assert_array_equal(cmd["mode"], tr.mode[held])
    # AND the replay of the log reproduces every one of them from the recorded inputs.
    rep = subprocess.run(
        [str(_quadd()), "replay", str(log), "--summary", str(tmp_path / "replay.json")],
        capture_output=True, text=True, timeout=600,
    )
    assert rep.returncode == 0, rep.stdout + rep.stderr
    report = json.loads((tmp_path / "replay.json").read_text())
    assert report["compared"] == ticks and report["mismatches"] == 0, report


def test_config_errors_name_the_file_and_key(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[loop]\nrate_hz = 5\n")
    with pytest.raises(quadrs.ParameterError, match=r"bad\.toml.*loop\.rate_hz"):
        quadrs.run_scenario("landing", config=bad)
    with pytest.raises(quadrs.ParameterError, match=r"<config dict>.*sim\.nope"):
        quadrs.run_scenario("hover", config={"sim": {"nope": 1}})
    with pytest.raises(quadrs.ParameterError, match=r"<config dict>.*mission\.example1_z_m"):
        quadrs.run_scenario("example1", config={"mission": {"example1_z_m": "high"}})


def test_a_paper_example_flies_the_daemons_definition_under_the_config(tmp_path: Path) -> None:
    # GIVEN a config that moves Example 1 to 5 m and runs the loop at 400 Hz
    cfg = {"mission": {"example1_z_m": -5.0}, "loop": {"rate_hz": 400, "physics_step_s": 0.0005}}
    tr = quadrs.run_scenario("example1", config=cfg, duration=2.0)
    # THEN the trace samples every physics step and the altitude law holds z = -5 m
    assert tr.t[1] - tr.t[0] == pytest.approx(5e-4)
    assert len(tr.t) == 4001
    assert np.abs(tr.column("z") + 5.0).max() < 1e-6
    # AND the daemon, given the same file, ends in the same state bit for bit
    f = tmp_path / "ex1.toml"
    f.write_text("[mission]\nexample1_z_m = -5.0\n[loop]\nrate_hz = 400\nphysics_step_s = 0.0005\n")
    summary = tmp_path / "s.json"
    subprocess.run(
        [str(_quadd()), "--sim", "--scenario", "example1", "--config", str(f), "--duration", "2",
         "--log", str(tmp_path / "ex1.mcap"), "--summary", str(summary),
         "--instance", f"py_ex1_{os.getpid()}"],
        check=True, capture_output=True,
    )
    s = json.loads(summary.read_text())
    assert s["final_state"] == tr.final_state.tolist()


def test_a_config_dict_equals_its_toml_file(tmp_path: Path) -> None:
    f = tmp_path / "q.toml"
    f.write_text("[sim]\nseed = 11\n[mission]\nhover_height_m = 1.8\n")
    a = quadrs.run_scenario("hover", config=f, duration=20.0)
    b = quadrs.run_scenario("hover", config={"sim": {"seed": 11}, "mission": {"hover_height_m": 1.8}}, duration=20.0)
    np.testing.assert_array_equal(a.state, b.state)
    # and the configured hover height is flown (1.8 m, not the default 1.5 m).
    assert a.phase_names[a.phase[-1]] == "hover"
    assert abs(-a.state[-1, 2] - 1.8) < 0.05


def test_ctrl_c_stops_a_long_vision_run(tmp_path: Path) -> None:
    import signal
    import sys
    import time

    # GIVEN an hour-long landing run in a child interpreter (which makes SIGINT raise: a child
    # inherits SIGINT ignored when this test runs in a background job, and Python then
    # installs no handler),
    script = tmp_path / "long.py"
    script.write_text(
        "import signal, sys\n"
        "try:\n"
        "    signal.signal(signal.SIGINT, signal.default_int_handler)\n"
        "    import quadrs\n"
        "    print('started', flush=True)\n"
        "    quadrs.run_scenario('hover', duration=3600.0)\n"
        "except KeyboardInterrupt:\n"
        "    print('interrupted', flush=True)\n"
        "    sys.exit(3)\n"
    )
    child = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "started"
        time.sleep(1.0)
        # WHEN it gets SIGINT, THEN KeyboardInterrupt ends it long before the hour is simulated.
        t0 = time.monotonic()
        child.send_signal(signal.SIGINT)
        out, _ = child.communicate(timeout=60)
        assert child.returncode == 3 and "interrupted" in out
        assert time.monotonic() - t0 < 30
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
