"""Every argument of the Python API that is out of range — a negative or huge integer, an int
too large for a float, a string for a number — raises a QuadrsError (a ValueError) naming the
argument, as the docs promise, never an OverflowError or a TypeError from the bindings."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

import quadrs
from quadrs import _quadrs

HUGE = 10**400  # an int no float holds
Z12 = np.zeros(12)


CASES: list[tuple[str, Callable[[], Any], str]] = [
    ("BatchSimulator threads=-1", lambda: quadrs.BatchSimulator(10, threads=-1), "threads"),
    ("BatchSimulator threads=2**40", lambda: quadrs.BatchSimulator(10, threads=2**40), "threads"),
    ("BatchSimulator threads=2**70", lambda: quadrs.BatchSimulator(10, threads=2**70), "threads"),
    ("BatchSimulator dt=huge", lambda: quadrs.BatchSimulator(10, dt=HUGE), "dt"),
    ("BatchSimulator dt=str", lambda: quadrs.BatchSimulator(10, dt="1ms"), "dt"),
    ("BatchSimulator steps=2**70", lambda: quadrs.BatchSimulator(10).step(np.zeros(10), np.zeros((10, 3)), steps=2**70), "steps"),
    ("Simulator dt=huge", lambda: quadrs.Simulator(dt=HUGE), "dt"),
    ("Simulator dt=None", lambda: quadrs.Simulator(dt=None), "dt"),
    ("render_camera seed=-1", lambda: quadrs.render_camera(Z12, seed=-1), "seed"),
    ("render_camera seed=2**64", lambda: quadrs.render_camera(Z12, seed=2**64), "seed"),
    ("render_camera seed=1.5", lambda: quadrs.render_camera(Z12, seed=1.5), "seed"),
    ("detect_markers fx=huge", lambda: quadrs.detect_markers(np.zeros((8, 8), np.uint8), HUGE, 1.0, 1.0, 1.0, 0.1), "fx"),
    ("detect_markers marker_size=str", lambda: quadrs.detect_markers(np.zeros((8, 8), np.uint8), 1.0, 1.0, 1.0, 1.0, "big"), "marker_size"),
    ("AltitudeLaw alpha=huge", lambda: quadrs.AltitudeLaw(alpha=HUGE), "alpha"),
    ("AltitudeLaw beta=huge", lambda: quadrs.AltitudeLaw(beta=HUGE), "beta"),
    ("Controller switch_time=huge", lambda: quadrs.Controller(switch_time=HUGE), "switch_time"),
    ("Controller.step t=huge", lambda: quadrs.Controller().step(HUGE, Z12), "t"),
    ("Controller.step yaw=huge", lambda: quadrs.Controller().step(0.0, Z12, yaw=HUGE), "yaw"),
    ("run_scenario seed=-1", lambda: quadrs.run_scenario("hover", seed=-1), "seed"),
    ("run_scenario seed=2**64", lambda: quadrs.run_scenario("hover", seed=2**64), "seed"),
    ("run_scenario config int=2**70", lambda: quadrs.run_scenario("hover", config={"sim": {"seed": 2**70}}), "seed"),
    ("monte_carlo n=2**70", lambda: quadrs.monte_carlo("example2", 2**70, progress=False), "n"),
    ("monte_carlo seed=-1", lambda: quadrs.monte_carlo("example2", 2, seed=-1, progress=False), "seed"),
    ("monte_carlo seed=2**64", lambda: quadrs.monte_carlo("example2", 2, seed=2**64, progress=False), "seed"),
    ("monte_carlo workers=-1", lambda: quadrs.monte_carlo("example2", 2, workers=-1, progress=False), "workers"),
    ("monte_carlo workers=2**40", lambda: quadrs.monte_carlo("example2", 2, workers=2**40, progress=False), "workers"),
    ("monte_carlo chunk_size=2**70", lambda: quadrs.monte_carlo("example2", 2, chunk_size=2**70, progress=False), "chunk_size"),
    ("sweep n=-1", lambda: quadrs.sweep("example2", {"torque_std": [0.0]}, -1, progress=False), "n"),
    ("MonteCarloJob first=-1", lambda: _quadrs.MonteCarloJob("example2", 1, first=-1), "first"),
    ("MonteCarloJob workers=2**70", lambda: _quadrs.MonteCarloJob("example2", 1, workers=2**70), "workers"),
    ("_failed_runs n=2**70", lambda: _quadrs._failed_runs("example2", 0, 2**70, 0, ""), "n"),
]


@pytest.mark.parametrize(("call", "name"), [(c, n) for _, c, n in CASES], ids=[i for i, _, _ in CASES])
def test_out_of_range_arguments_are_quadrs_errors_naming_them(call: Callable[[], Any], name: str) -> None:
    with pytest.raises(quadrs.QuadrsError) as err:
        call()
    assert isinstance(err.value, ValueError)
    assert name in str(err.value)


def test_defaults_still_apply_when_the_arguments_are_left_out() -> None:
    assert quadrs.Simulator().dt == 1e-3 and quadrs.BatchSimulator(3).dt == 1e-3
    assert quadrs.BatchSimulator(3).threads == 1
    assert np.array_equal(quadrs.render_camera(Z12 - [0, 0, 1.5, 0, 0, 0, 0, 0, 0, 0, 0, 0]), quadrs.render_camera(Z12 - [0, 0, 1.5, 0, 0, 0, 0, 0, 0, 0, 0, 0], seed=0))
    law = quadrs.AltitudeLaw()
    assert law.thrust(Z12, 0.0) == quadrs.AltitudeLaw(alpha=4.0, beta=4.0).thrust(Z12, 0.0)
    assert quadrs.Controller().step(0.0, Z12)["mode"] == quadrs.Controller().step(0, Z12, yaw=0)["mode"]
    # Python ints and numpy scalars are real numbers.
    assert quadrs.Simulator(dt=np.float32(0.5)).dt == 0.5 and quadrs.BatchSimulator(3, dt=1).dt == 1.0
