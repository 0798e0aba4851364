"""The vision scenarios (hover, landing) from Python: camera, filters, mission in the loop."""

from __future__ import annotations

import numpy as np
import pytest

import quadrs


@pytest.fixture(scope="module")
def landing() -> quadrs.Trace:
    return quadrs.run_scenario("landing", seed=3)


def test_landing_trace_shapes_and_result(landing: quadrs.Trace) -> None:
    tr = landing
    n = len(tr.t)
    assert tr.state.shape == (n, 12) and tr.estimate.shape == (n, 12)
    assert tr.marker_visible.shape == (n,) and tr.marker_visible.dtype == bool
    assert tr.estimate_std.shape == (n, 3) and tr.phase.shape == (n,)
    assert np.allclose(np.diff(tr.t), 1e-3)
    m = tr.metrics
    assert m["landed"] and not m["landed_in_place"]
    assert m["touchdown"]["error_m"] <= 0.05 and m["touchdown"]["speed"] <= 0.3
    # The estimate tracks the truth while the marker is in view.
    vis = tr.marker_visible
    err = np.abs(tr.estimate[vis, :3] - tr.state[vis, :3])
    assert np.median(err) < 0.02
    assert {"align", "slide", "hover", "descend", "touchdown"} <= {tr.phase_names[p] for p in set(tr.phase)}


def test_landing_is_reproducible_and_seed_dependent(landing: quadrs.Trace) -> None:
    again = quadrs.run_scenario("landing", seed=3, duration=6.0)
    np.testing.assert_array_equal(again.state, landing.state[: len(again.t)])
    other = quadrs.run_scenario("landing", seed=4, duration=6.0)
    assert not np.array_equal(other.state[0], landing.state[0])


def test_vision_option_errors() -> None:
    with pytest.raises(quadrs.ParameterError, match="unknown option"):
        quadrs.run_scenario("landing", switch_time=3.0)
    with pytest.raises(quadrs.ParameterError, match="occlusion_duration"):
        quadrs.run_scenario("landing", occlusion_after_descent=1.0)
    with pytest.raises(quadrs.ParameterError, match="hover, landing"):
        quadrs.run_scenario("landin")


def test_monte_carlo_landing_same_for_1_and_2_workers() -> None:
    def arrays(r):
        return r if isinstance(r, dict) else {k: r[k].to_numpy() for k in r.columns}

    one = arrays(quadrs.monte_carlo("landing", 2, seed=11, workers=1, progress=False))
    two = arrays(quadrs.monte_carlo("landing", 2, seed=11, workers=2, progress=False))
    for k in ("touchdown_x", "touchdown_y", "touchdown_speed", "time", "success"):
        np.testing.assert_array_equal(one[k], two[k], err_msg=k)
    assert np.all(one["success"])
    assert np.all(np.hypot(one["touchdown_x"], one["touchdown_y"]) <= 0.05)


def test_an_accelerometer_fault_trips_the_estimator_failsafe_and_it_lands_level() -> None:
    healthy = quadrs.run_scenario("landing", seed=3)
    assert healthy.metrics["estimator_fault"] is None
    tr = quadrs.run_scenario("landing", seed=3, accel_fault=(0.0, 0.0, 3.0), accel_fault_after_hover=1.0)
    m = tr.metrics
    fault = m["estimator_fault"]
    assert fault is not None and fault["reason"] == "climb_rate_inconsistent"
    names = [tr.phase_names[p] for p in tr.phase]
    after = np.array([n == "failsafe_descent" for n in names])
    assert after.any() and np.all(tr.mode[after] == 1)
    # Level and a controlled sink rate while descending on the fallback (0.5 s after entry).
    settled = after & (tr.t >= fault["t"] + 0.5)
    tilt = np.max(np.abs(tr.state[settled, 6:8]))
    assert tilt < np.radians(5.0)
    assert m["landed"] and m["touchdown"]["speed"] <= 0.5
    with pytest.raises(quadrs.ParameterError, match="accel_fault_after_hover needs accel_fault"):
        quadrs.run_scenario("landing", accel_fault_after_hover=1.0)
