"""The wait of a campaign: a sweep of many one-run points against one campaign of as many runs.

    python py/bench/bench_sweep_wait.py [--points 100] [--repeat 3] [--executor] [--json FILE]

A sweep runs one Rust job per grid point in process, so whatever a campaign waits per job it
waits per point. This times ``quadrs.sweep("example2", {"torque_std": [...]}, n=1)`` over
``--points`` points (each one paper run of ``--duration`` s, default 0.1: well under a
millisecond of computing), and ``quadrs.monte_carlo("example2", --points)`` — the same work
as one job — for comparison, both on one thread; with ``--executor`` also the sweep on
a 2-process ``ProcessPoolExecutor`` (one chunk per point). It prints the median wall time
over ``--repeat`` repeats, the sweep's time per point and its overhead over the campaign per
point, with the load average: the machine is shared, so read the figures beside it.

Before the in-process wait returned on completion (``time.sleep(0.05)`` polling), each point
cost at least 50 ms; run it with an older checkout on ``PYTHONPATH`` to see the difference.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import quadrs


def _timed(f: Any) -> float:
    t0 = time.perf_counter()
    f()
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=100, help="grid points of one run each (default 100)")
    ap.add_argument("--duration", type=float, default=0.1, help="simulated seconds per run (default 0.1)")
    ap.add_argument("--repeat", type=int, default=3, help="repeats; the median is reported (default 3)")
    ap.add_argument("--executor", action="store_true", help="also on a 2-process ProcessPoolExecutor")
    ap.add_argument("--json", help="also write the figures to this file")
    a = ap.parse_args(argv)
    grid = {"torque_std": [0.001 * i for i in range(a.points)]}
    load0 = os.getloadavg()[0]
    # Warm-up: imports (pandas) and the first job outside the timings.
    run = {"duration": a.duration, "workers": 1, "progress": False}
    quadrs.sweep("example2", {"torque_std": [0.0]}, n=1, **run)
    sweep_s, mc_s, pool_s = [], [], []
    with ProcessPoolExecutor(2) as pool:
        if a.executor:
            quadrs.sweep("example2", {"torque_std": [0.0, 0.1]}, n=1, executor=pool, **run)
        for _ in range(a.repeat):
            sweep_s.append(_timed(lambda: quadrs.sweep("example2", grid, n=1, **run)))
            mc_s.append(_timed(lambda: quadrs.monte_carlo("example2", a.points, torque_std=0.05, **run)))
            if a.executor:
                pool_s.append(
                    _timed(lambda: quadrs.sweep("example2", grid, n=1, executor=pool, chunk_size=1, **run))
                )
    out: dict[str, Any] = {
        "points": a.points,
        "sweep_in_process_s": statistics.median(sweep_s),
        "monte_carlo_same_runs_s": statistics.median(mc_s),
        "load_before": load0,
        "load_after": os.getloadavg()[0],
    }
    out["sweep_per_point_ms"] = 1e3 * out["sweep_in_process_s"] / a.points
    out["overhead_per_point_ms"] = 1e3 * (out["sweep_in_process_s"] - out["monte_carlo_same_runs_s"]) / a.points
    if a.executor:
        out["sweep_on_pool_s"] = statistics.median(pool_s)
    print(f"{a.points} one-run points of {a.duration} s, median of {a.repeat} (load {load0:.2f} -> {out['load_after']:.2f}):")
    print(f"  sweep in process        {out['sweep_in_process_s']:7.3f} s  ({out['sweep_per_point_ms']:.1f} ms per point)")
    print(f"  monte_carlo, same runs  {out['monte_carlo_same_runs_s']:7.3f} s")
    print(f"  overhead per point      {out['overhead_per_point_ms']:7.1f} ms")
    if a.executor:
        print(f"  sweep on a 2-process pool {out['sweep_on_pool_s']:5.3f} s")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=2)
    return out


if __name__ == "__main__":
    main()
