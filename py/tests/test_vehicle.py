"""The configured vehicle, camera and pad from Python: dotted configuration keys as overrides
(``run_scenario(..., **{"truth.m": 0.96})``), sweeps over them, and their errors."""

from __future__ import annotations

import numpy as np
import pytest

import quadrs


def test_a_dotted_truth_key_changes_the_simulated_vehicle_not_the_design() -> None:
    # GIVEN the same seeded landing with the default truth and with a 20 % heavier truth
    base = quadrs.run_scenario("landing", seed=31, camera="projected", duration=14.0)
    heavy = quadrs.run_scenario("landing", seed=31, camera="projected", duration=14.0, **{"truth.m": 0.96})
    # THEN the flights differ, and the heavier truth needs about 20 % more thrust in the hover
    # (the vertical disturbance observer finds it; the design still thinks 0.8 kg).
    assert not np.array_equal(base.state, heavy.state)
    hover = (base.t > 11.0) & (base.t < 14.0)
    ratio = heavy.u[hover].mean() / base.u[hover].mean()
    assert 1.12 < ratio < 1.28, ratio
    # AND the same key in a config dict is the same run, bit for bit.
    again = quadrs.run_scenario("landing", config={"truth": {"m": 0.96}}, seed=31, camera="projected", duration=14.0)
    np.testing.assert_array_equal(again.state, heavy.state)


def test_sweep_over_truth_keys_gives_one_row_per_run_and_point() -> None:
    df = quadrs.sweep("landing", {"truth.m": [0.8, 0.96], "truth.b": [2.88e-7, 2.448e-7]}, 2, seed=40,
                      camera="projected")
    assert len(df) == 8
    assert set(df["truth.m"]) == {0.8, 0.96} and set(df["truth.b"]) == {2.88e-7, 2.448e-7}
    # Common random numbers: run i of every point draws from the same seed ...
    seeds = df.groupby(["truth.m", "truth.b"])["seed"].apply(tuple)
    assert len(set(seeds)) == 1
    # ... and the truth changes the touchdowns (the key does what it says).
    td = df.groupby(["truth.m", "truth.b"])["touchdown_error_m"].apply(tuple)
    assert len(set(td)) == 4
    assert df["success"].all(), df[["truth.m", "truth.b", "success", "touchdown_error_m"]]


def test_the_true_camera_latency_delays_the_fixes_the_stack_compensates_for_less() -> None:
    # GIVEN the same landing with the camera 70 ms slower than the estimator assumes
    a = quadrs.run_scenario("landing", seed=33, camera="projected", duration=12.0)
    b = quadrs.run_scenario("landing", seed=33, camera="projected", duration=12.0, **{"truth.camera_latency_s": 0.12})
    # THEN the first marker fix arrives 70 ms later in the slower world (the frames are
    # captured at the same instants, delivered after the true latency).
    first = lambda tr: tr.t[np.argmax(tr.marker_visible)]
    assert first(b) - first(a) == pytest.approx(0.07, abs=0.011)
    # AND a latency the simulated camera cannot hold is refused, naming the key.
    with pytest.raises(quadrs.ParameterError, match=r"camera latency"):
        quadrs.run_scenario("landing", **{"truth.camera_latency_s": 1.0})


def test_a_dotted_key_at_its_default_is_the_run_without_it() -> None:
    a = quadrs.run_scenario("landing", camera="projected", duration=6.0)
    b = quadrs.run_scenario("landing", camera="projected", duration=6.0, **{"truth.m": 0.8, "sim.gusts": False})
    np.testing.assert_array_equal(a.state, b.state)
    np.testing.assert_array_equal(a.u, b.u)


def test_bad_dotted_keys_name_the_key() -> None:
    with pytest.raises(quadrs.ParameterError, match=r"truth\.mass"):
        quadrs.run_scenario("landing", **{"truth.mass": 1.0})
    with pytest.raises(quadrs.ParameterError, match=r"no configuration section \[nope\]"):
        quadrs.run_scenario("landing", **{"nope.m": 1.0})
    with pytest.raises(quadrs.ParameterError, match=r"camera\.fx_px"):
        quadrs.run_scenario("hover", **{"camera.fx_px": -3.0})
    # A vehicle the design cannot fly is refused before anything flies.
    with pytest.raises(quadrs.ParameterError, match=r"vehicle\.b.*thrust-to-weight"):
        quadrs.run_scenario("landing", **{"vehicle.m": 1.5})
