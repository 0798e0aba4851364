"""The Monte Carlo memory bound: a job of a million runs keeps rows only for the runs it finished.

The defect it guards against: the job allocated ``vec![None; n]`` result rows up front (n = 1e9
aborted the interpreter on a 128 GB allocation; n = 1e6 touched ~130 MB before the first run).
Resident memory is read from ``/proc/self/status`` (VmRSS: the pages touched, which an up-front
``vec![None; n]`` writes), so the bound is on what the job really uses.
"""

from __future__ import annotations

import sys
import time

import pytest

import quadrs
from quadrs import _quadrs

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/self/status")


def _rss_bytes() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    raise AssertionError("no VmRSS in /proc/self/status")


def test_a_million_run_job_started_and_cancelled_does_not_allocate_its_rows_up_front() -> None:
    # Warm up: the scenario, the thread pool and the allocator's arenas once, so the
    # measurement below sees the job's own allocations.
    _quadrs.MonteCarloJob("example1", 2, seed=1, workers=1, duration=0.05).join()
    before = _rss_bytes()
    job = _quadrs.MonteCarloJob("example1", quadrs_max_runs(), seed=1, workers=1, duration=0.05)
    try:
        deadline = time.monotonic() + 30
        while job.done() < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
        during = _rss_bytes()
        assert job.done() >= 3, "the job did not start"
    finally:
        job.cancel()
    rows = job.join(partial=True)
    done = len(rows["run"])
    assert list(rows["run"]) == list(range(done)), "the rows are the first runs, in order"
    assert 3 <= done < 1_000_000
    assert job.cancelled
    # 10^6 rows of ~136 B would be ~130 MB; the job's own threads and the runs done are a few MB.
    growth = during - before
    assert growth < 32 * 2**20, f"RSS grew {growth / 2**20:.1f} MiB for {done} runs of a 10^6-run job"


def quadrs_max_runs() -> int:
    """The largest n a job takes (``MAX_RUNS``): one more is refused with a ValueError."""
    with pytest.raises(ValueError, match="n must be an integer in"):
        _quadrs.MonteCarloJob("example1", 1_000_001, seed=1, workers=1)
    return 1_000_000


def test_monte_carlo_refuses_more_runs_than_the_bound_before_starting() -> None:
    with pytest.raises(ValueError, match="1000000"):
        quadrs.monte_carlo("example1", 10**9)
