"""The 1000-run landing sweep over four wind speeds, in one call on a local Dask cluster.

    python py/bench/sweep_wind_dask.py [--n 250] [--gust-peaks 0,1,2,3] [--camera projected]
                                       [--workers 2] [--seed 0] [--csv FILE] [--json FILE]

Starts a ``LocalCluster(n_workers=2, processes=True, threads_per_worker=1)``, then times the one
call ``quadrs.sweep("landing", {"gust_peak": [0, 1, 2, 3]}, n=250, executor=client,
camera="projected")`` (cluster start-up outside the timing) and prints its wall time, the rows,
and the wind table (:func:`quadrs.figures.wind_stats`: per gust peak the runs, touchdowns,
success rate, touchdown-error p50 and p95 [m]).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from typing import Any

import quadrs
from quadrs import figures


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=250, help="runs per gust peak (default 250)")
    ap.add_argument("--gust-peaks", default="0,1,2,3", help="comma-separated gust peaks [m/s] (default 0,1,2,3)")
    ap.add_argument("--camera", choices=("rendered", "projected"), default="projected")
    ap.add_argument("--workers", type=int, default=2, help="Dask worker processes (default 2)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--csv", help="also write the sweep's rows here")
    ap.add_argument("--json", help="also write the results here")
    args = ap.parse_args(argv)
    peaks = [float(g) for g in args.gust_peaks.split(",")]

    from dask.distributed import Client, LocalCluster

    load_before = os.getloadavg()
    with LocalCluster(
        n_workers=args.workers, processes=True, threads_per_worker=1, dashboard_address=":0"
    ) as cluster, Client(cluster) as client:
        client.wait_for_workers(args.workers)
        t0 = time.perf_counter()
        df = quadrs.sweep(
            "landing", {"gust_peak": peaks}, n=args.n, seed=args.seed, executor=client, camera=args.camera
        )
        wall = time.perf_counter() - t0
    load_after = os.getloadavg()
    stats = figures.wind_stats(df)
    print(
        f"sweep: landing, gust_peak {peaks}, n = {args.n} each ({len(df)} runs), camera {args.camera}, "
        f"{args.workers} Dask workers: {wall:.1f} s wall ({len(df) / wall:.2f} runs/s); "
        f"load average {load_before[0]:.1f} -> {load_after[0]:.1f}"
    )
    print(stats.to_string(index=False, float_format=lambda x: f"{x:.4f}"))
    if args.csv:
        df.to_csv(args.csv, index=False)
    res = {
        "runs": len(df),
        "wall_s": wall,
        "runs_per_s": len(df) / wall,
        "camera": args.camera,
        "workers": args.workers,
        "interrupted": bool(df.attrs.get("interrupted", False)),
        "wind": stats.to_dict(orient="records"),
        "load_average_before": load_before,
        "load_average_after": load_after,
    }
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)
    return res


if __name__ == "__main__":
    main()
