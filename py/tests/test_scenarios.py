"""run_scenario and monte_carlo: the paper's examples from Python."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

import quadrs


@pytest.fixture(scope="module")
def example3() -> quadrs.Trace:
    return quadrs.run_scenario("example3")


def test_example3_shapes_switch_and_return(example3: quadrs.Trace) -> None:
    tr = example3
    n = 20001
    assert tr.t.shape == (n,) and tr.state.shape == (n, 12)
    assert tr.u.shape == (n,) and tr.moments.shape == (n, 3) and tr.mode.shape == (n,)
    assert tr.omega.shape == (n, 4)
    assert tr.t[1] - tr.t[0] == pytest.approx(1e-3)
    assert tr.t[-1] == pytest.approx(20.0)
    # Mode 1 until the switch at t = 8 s, mode 2 from then on: row i holds the mode that flew
    # the step ending at t[i], so the sample at 8 s is the last of mode 1.
    assert np.all(tr.mode[tr.t < 8.0 + 1e-9] == 1)
    assert np.all(tr.mode[tr.t > 8.0 + 1e-9] == 2)
    # The torque pulse (5 s <= t < 7 s) drifted the vehicle; mode 2 brought it back.
    drift = np.hypot(tr.column("x"), tr.column("y"))
    assert drift[8000] > 0.1
    assert np.hypot(*tr.final_state[:2]) < 0.01
    assert abs(tr.final_state[2]) < 0.01
    assert tr.estimate is None and tr.marker_visible is None


def test_example1_attitude_converges_at_constant_altitude() -> None:
    tr = quadrs.run_scenario("example1")
    np.testing.assert_allclose(tr.state[0, 6:8], [np.pi / 6, -np.pi / 6])
    assert np.max(np.abs(tr.column("z") + 10.0)) < 1e-6
    assert np.max(np.abs(tr.final_state[6:9])) < 1e-3


def test_runs_are_deterministic(example3: quadrs.Trace) -> None:
    again = quadrs.run_scenario("example3")
    np.testing.assert_array_equal(again.state, example3.state)
    np.testing.assert_array_equal(again.u, example3.u)


def test_seed_changes_perturbed_runs_reproducibly() -> None:
    kw = dict(duration=2.0, initial_attitude_std=0.05)
    a = quadrs.run_scenario("example1", seed=1, **kw)
    b = quadrs.run_scenario("example1", seed=1, **kw)
    c = quadrs.run_scenario("example1", seed=2, **kw)
    np.testing.assert_array_equal(a.state, b.state)
    assert not np.array_equal(a.state[0], c.state[0])
    # The perturbation really moved ξ(0) away from the pinned [π/6, −π/6, 0].
    assert np.max(np.abs(a.state[0, 6:9] - [np.pi / 6, -np.pi / 6, 0.0])) > 1e-3


def test_switch_time_and_duration_overrides() -> None:
    tr = quadrs.run_scenario("example2", duration=3.0, switch_time=1.0)
    assert tr.t[-1] == pytest.approx(3.0)
    # The sample at the switch (t = 1 s) ends the last step flown in mode 1.
    assert tr.mode[1000] == 1 and tr.mode[1001] == 2


def test_params_override_changes_the_run() -> None:
    heavy = quadrs.run_scenario("example1", duration=1.0, params=quadrs.Params(m=1.6))
    # Lemma 2 compensates mass exactly: u = m (g + ...) / cos θ cos φ scales with m.
    light = quadrs.run_scenario("example1", duration=1.0)
    np.testing.assert_allclose(heavy.u, 2.0 * light.u, rtol=1e-9)


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [
        ({"name": "example9"}, "example1, example2, example3"),
        ({"name": "example1", "duration": -1.0}, "duration must be > 0"),
        ({"name": "example1", "duration": float("nan")}, "finite"),
        ({"name": "example1", "bogus": 1.0}, "unknown scenario option"),
        ({"name": "example1", "initial_attitude_std": -0.1}, "standard deviation"),
        ({"name": "example1", "params": 3}, "quadrs.Params"),
    ],
)
def test_scenario_errors(kwargs: dict, needle: str) -> None:
    name = kwargs.pop("name")
    with pytest.raises(quadrs.ParameterError, match=needle):
        quadrs.run_scenario(name, **kwargs)


def as_arrays(res) -> dict[str, np.ndarray]:
    if isinstance(res, dict):
        return res
    return {k: res[k].to_numpy() for k in res.columns}


def test_monte_carlo_is_independent_of_worker_count() -> None:
    kw = dict(duration=3.0, initial_attitude_std=0.05, initial_rate_std=0.1)
    one = as_arrays(quadrs.monte_carlo("example1", 6, seed=7, workers=1, progress=False, **kw))
    two = as_arrays(quadrs.monte_carlo("example1", 6, seed=7, workers=2, progress=False, **kw))
    assert set(one) >= {"final_x", "final_y", "final_z", "success", "max_tilt_rad"}
    for k in one:
        np.testing.assert_array_equal(one[k], two[k], err_msg=k)
    other = as_arrays(quadrs.monte_carlo("example1", 6, seed=8, workers=2, progress=False, **kw))
    assert not np.array_equal(one["max_tilt_rad"], other["max_tilt_rad"])
    # Lemma 1 recovers every perturbed start: all converge in attitude.
    assert np.all(one["completed"])


def test_monte_carlo_matches_single_runs() -> None:
    kw = dict(duration=2.0, initial_attitude_std=0.05)
    mc = as_arrays(quadrs.monte_carlo("example1", 3, seed=5, workers=2, progress=False, **kw))
    # Run i of seed s draws from stream (s, i); run 0 of run_scenario(seed=s) uses stream (s, 0).
    single = quadrs.run_scenario("example1", seed=5, **kw)
    assert mc["final_z"][0] == pytest.approx(single.final_state[2], abs=0)


def test_monte_carlo_errors() -> None:
    with pytest.raises(quadrs.ParameterError, match="positive integer"):
        quadrs.monte_carlo("example1", 0)
    with pytest.raises(quadrs.ParameterError, match="workers"):
        quadrs.monte_carlo("example1", 2, workers=0, progress=False)
    with pytest.raises(quadrs.ParameterError, match="example1, example2, example3"):
        quadrs.monte_carlo("nope", 2, progress=False)


def test_params_pickle_round_trip_for_workers() -> None:
    p = quadrs.Params(m=0.9)
    assert pickle.loads(pickle.dumps(p)) == p
