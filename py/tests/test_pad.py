"""Issue 16: the pad's heading and motion are scenario options that fly the same from
`quadd --sim` (the `[sim]` keys) and from Python (the `pad_yaw`, `pad_velocity` overrides)."""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path

import pytest

import quadrs

ROOT = Path(__file__).resolve().parents[2]
QUADD = ROOT / "target" / "release" / "quadd"


def test_pad_options_fly_the_same_from_the_daemon_config_and_python(tmp_path: Path) -> None:
    if not QUADD.exists():
        pytest.fail(f"{QUADD} is missing: build it first (make build)")
    # GIVEN a landing on a pad turned 0.7 rad and driving north at 0.5 m/s, as daemon config
    config = tmp_path / "pad.toml"
    config.write_text("[sim]\nseed = 23\npad_yaw_rad = 0.7\npad_velocity_m_s = [0.5, 0.0]\n")
    plain = tmp_path / "plain.toml"
    plain.write_text("[sim]\nseed = 23\n")
    summary = tmp_path / "s.json"
    # WHEN the daemon flies it, Python flies the config, and Python flies the plain config with
    # the options as overrides,
    run = subprocess.run(
        [str(QUADD), "--sim", "--config", str(config), "--summary", str(summary),
         "--log", str(tmp_path / "l.mcap"), "--instance", "pyeqpad"],
        capture_output=True, text=True, timeout=600,
    )
    assert run.returncode == 0, run.stderr
    daemon = json.loads(summary.read_text())["touchdown"]
    from_config = quadrs.run_scenario("landing", config=config).metrics["touchdown"]
    from_overrides = quadrs.run_scenario(
        "landing", config=plain, pad_yaw=0.7, pad_velocity=[0.5, 0.0]
    ).metrics["touchdown"]
    # THEN all three touch down at the same place relative to the pad, bit for bit,
    for k in ("x", "y", "speed", "error_m", "yaw_error_rad"):
        assert daemon[k] == from_config[k] == from_overrides[k], k
    # on the pad and on its heading.
    assert daemon["error_m"] <= 0.10
    assert abs(daemon["yaw_error_rad"]) <= math.radians(2.0)
    # The plain landing is a different run (the options did something).
    still = quadrs.run_scenario("landing", config=plain).metrics["touchdown"]
    assert still["t"] != from_config["t"]


def test_bad_pad_options_are_errors_naming_them(tmp_path: Path) -> None:
    with pytest.raises(quadrs.ParameterError, match="pad_velocity"):
        quadrs.run_scenario("landing", pad_velocity=0.5)
    with pytest.raises(quadrs.ParameterError, match="pad_yaw"):
        quadrs.run_scenario("landing", pad_yaw="north")
    bad = tmp_path / "bad.toml"
    bad.write_text("[sim]\npad_velocity_m_s = [9.0, 0.0]\n")
    with pytest.raises(quadrs.ParameterError, match=r"bad\.toml.*sim\.pad_velocity_m_s"):
        quadrs.run_scenario("landing", config=bad)
