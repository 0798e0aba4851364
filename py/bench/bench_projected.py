"""The projected camera against the rendered one, in one run: cost per landing and landing figures.

    python py/bench/bench_projected.py [--n 100] [--seed 5000] [--json FILE]

For each of ``--n`` seeds (5000… by default; no test uses them) the same landing is flown with
``camera="rendered"`` and with ``camera="projected"``, one after the other on one core (so a load
change on this shared machine hits both alike), each timed alone. It prints the median wall time
and the median CPU time (this process's user + system time: the run is one thread of it) per
landing of each camera and their ratios (goal ≥ 10×, aim 50×), the success counts, and the
touchdown error p50/p95 of each over its successful runs and their differences (goal: same
success count, |Δp95| ≤ 1 cm). The load average before and after is printed beside them.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import time
from typing import Any

import numpy as np

import quadrs


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def one(seed: int, camera: str) -> tuple[dict[str, Any], float, float]:
    """One landing (its Monte Carlo row), its wall time [s] and its CPU time [s]."""
    c0 = _cpu_s()
    t0 = time.perf_counter()
    r = quadrs.monte_carlo("landing", 1, seed=seed, workers=1, progress=False, camera=camera)
    wall = time.perf_counter() - t0
    cpu = _cpu_s() - c0
    row = r.iloc[0].to_dict() if hasattr(r, "iloc") else {k: v[0] for k, v in r.items()}
    return row, wall, cpu


def figures(rows: list[dict[str, Any]]) -> dict[str, Any]:
    ok = np.array([bool(r["success"]) for r in rows])
    err = np.array([float(r["touchdown_error_m"]) for r in rows])
    good = err[ok]
    return {
        "runs": len(rows),
        "successes": int(ok.sum()),
        "error_p50_m": float(np.percentile(good, 50)) if good.size else float("nan"),
        "error_p95_m": float(np.percentile(good, 95)) if good.size else float("nan"),
        "error_max_m": float(good.max()) if good.size else float("nan"),
        "failed_seeds": [int(r["seed"]) for r, s in zip(rows, ok) if not s],
    }


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100, help="seeds (default 100)")
    ap.add_argument("--seed", type=int, default=5000, help="first seed (default 5000)")
    ap.add_argument("--json", help="also write the results here")
    args = ap.parse_args(argv)

    for cam in ("rendered", "projected"):
        one(args.seed, cam)  # warm-up (first import, thread pool, page cache)
    load_before = os.getloadavg()
    rows: dict[str, list[dict[str, Any]]] = {"rendered": [], "projected": []}
    walls: dict[str, list[float]] = {"rendered": [], "projected": []}
    cpus: dict[str, list[float]] = {"rendered": [], "projected": []}
    for s in range(args.seed, args.seed + args.n):
        for cam in ("rendered", "projected"):
            row, wall, cpu = one(s, cam)
            rows[cam].append(row)
            walls[cam].append(wall)
            cpus[cam].append(cpu)
    load_after = os.getloadavg()

    res: dict[str, Any] = {"n": args.n, "first_seed": args.seed}
    for cam in ("rendered", "projected"):
        res[f"{cam}_median_wall_s_per_landing"] = float(np.median(walls[cam]))
        res[f"{cam}_median_cpu_s_per_landing"] = float(np.median(cpus[cam]))
        res[cam] = figures(rows[cam])
    res["speed_ratio_median_wall"] = (
        res["rendered_median_wall_s_per_landing"] / res["projected_median_wall_s_per_landing"]
    )
    res["speed_ratio_median_cpu"] = res["rendered_median_cpu_s_per_landing"] / res["projected_median_cpu_s_per_landing"]
    res["success_difference"] = res["projected"]["successes"] - res["rendered"]["successes"]
    res["p50_difference_m"] = res["projected"]["error_p50_m"] - res["rendered"]["error_p50_m"]
    res["p95_difference_m"] = res["projected"]["error_p95_m"] - res["rendered"]["error_p95_m"]
    res["load_average_before"] = load_before
    res["load_average_after"] = load_after
    print(json.dumps(res, indent=2))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)
    return res


if __name__ == "__main__":
    main()
