"""Strong gusts (issue 16): the mode-2 gust feed-forward keeps landings on the pad at 3 m/s."""

from __future__ import annotations

import numpy as np
import pytest

import quadrs

# Seeds 1000 and up are the benchmark's (py/bench/bench_gusts.py); these are the test's own.
SEED = 300
N = 6
OFF = {"controller": {"gust_feedforward_limit_m_s2": 0.0}}


@pytest.fixture(scope="module")
def gust_runs():
    on = quadrs.monte_carlo("landing", N, seed=SEED, gust_peak=3.0, progress=False)
    off = quadrs.monte_carlo("landing", N, seed=SEED, gust_peak=3.0, config=OFF, progress=False)
    return on, off


def test_landings_in_3_m_s_gusts_touch_down_within_10_cm(gust_runs) -> None:
    on, _ = gust_runs
    assert on["success"].all(), on[["run", "reason"]]
    err = on["touchdown_error_m"].to_numpy()
    assert np.max(err) <= 0.10, err


def test_the_feed_forward_is_what_keeps_them_there(gust_runs) -> None:
    # The same seeds (same gusts, same start offsets) with the observer's output capped at 0:
    # the proportional law alone is pushed further off the pad.
    on, off = gust_runs
    e_on = on["touchdown_error_m"].to_numpy()
    e_off = off["touchdown_error_m"].to_numpy()
    assert np.nanmean(e_off) >= 1.5 * np.mean(e_on), (e_on, e_off)


def test_bad_feed_forward_keys_name_the_key() -> None:
    with pytest.raises(quadrs.QuadrsError, match="controller.gust_feedforward_limit_m_s2"):
        quadrs.run_scenario("landing", duration=1.0, config={"controller": {"gust_feedforward_limit_m_s2": -1.0}})
    with pytest.raises(quadrs.QuadrsError, match="controller.gust_feedforward_time_constant_s"):
        quadrs.run_scenario("landing", duration=1.0, config={"controller": {"gust_feedforward_time_constant_s": 0.0}})
