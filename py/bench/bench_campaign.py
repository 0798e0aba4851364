"""Monte Carlo throughput on a local Dask cluster: 2 worker processes against 1.

    python py/bench/bench_campaign.py [--scenario landing] [--n 8] [--seed 0] [--camera projected]
                                      [--chunk-size 1] [--repeat 3] [--json FILE]

The same campaign (``--n`` runs of ``--scenario``, ``--chunk-size`` runs per chunk, with the
simulated ``--camera``) runs in process (the reference rows), then ``--repeat`` times on a
``LocalCluster(n_workers=1)`` and as often on a ``LocalCluster(n_workers=2)``
(``processes=True, threads_per_worker=1``), the repeats alternating 1, 2, 1, 2, … so a load
change on this shared machine hits both. Cluster start-up and the workers' first import are
outside the timings. It prints wall-clock throughput (runs/s, median over the repeats) and the
2-vs-1 ratio of the median wall times (goal ≥ 1.6; each repeat's ratio too),
the workers' CPU seconds per run (from their rusage, so a busy machine shows as wall time
without CPU time), the load average before and after, and whether every Dask row equals the
in-process row bit for bit. This machine is shared: read the ratio beside the load average.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import time
from typing import Any

import quadrs


def _worker_cpu_s() -> float:
    """This (worker) process's user + system CPU time [s]."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _warm() -> bool:
    import quadrs  # noqa: F401 - the import is the warm-up

    return True


def on_dask(
    client: Any, scenario: str, n: int, seed: int, chunk_size: int, overrides: dict[str, Any]
) -> tuple[Any, float, float]:
    """The campaign on a started cluster: (rows, wall seconds, worker CPU seconds)."""
    cpu0 = sum(client.run(_worker_cpu_s).values())
    t0 = time.perf_counter()
    df = quadrs.monte_carlo(
        scenario, n, seed=seed, executor=client, chunk_size=chunk_size, progress=False, **overrides
    )
    wall = time.perf_counter() - t0
    cpu = sum(client.run(_worker_cpu_s).values()) - cpu0
    return df, wall, cpu


def cluster(workers: int) -> tuple[Any, Any]:
    """A started local cluster of ``workers`` single-threaded processes and its client."""
    from dask.distributed import Client, LocalCluster

    c = LocalCluster(n_workers=workers, processes=True, threads_per_worker=1, dashboard_address=":0")
    client = Client(c)
    client.wait_for_workers(workers)
    client.run(_warm)
    return c, client


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="landing")
    ap.add_argument("--n", type=int, default=8, help="runs (default 8)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--camera", choices=("rendered", "projected"), help="vision scenarios: the simulated camera")
    ap.add_argument("--chunk-size", type=int, default=1, help="runs per chunk (default 1)")
    ap.add_argument("--repeat", type=int, default=1, help="timed repeats per worker count (default 1)")
    ap.add_argument("--json", help="also write the results here")
    args = ap.parse_args(argv)
    overrides: dict[str, Any] = {}
    if args.scenario.startswith("example"):
        overrides = {"torque_std": 0.5, "initial_attitude_std": 0.02}
    if args.camera:
        overrides["camera"] = args.camera

    load_before = os.getloadavg()
    t0 = time.perf_counter()
    ref = quadrs.monte_carlo(args.scenario, args.n, seed=args.seed, workers=2, progress=False, **overrides)
    wall_in_process = time.perf_counter() - t0
    c1, client1 = cluster(1)
    c2, client2 = cluster(2)
    walls: dict[int, list[float]] = {1: [], 2: []}
    cpus: dict[int, list[float]] = {1: [], 2: []}
    rows: dict[int, list[Any]] = {1: [], 2: []}
    try:
        for _ in range(args.repeat):
            for w, client in ((1, client1), (2, client2)):
                df, wall, cpu = on_dask(client, args.scenario, args.n, args.seed, args.chunk_size, overrides)
                rows[w].append(df)
                walls[w].append(wall)
                cpus[w].append(cpu)
    finally:
        for client, c in ((client1, c1), (client2, c2)):
            client.close()
            c.close()
    load_after = os.getloadavg()
    import statistics

    wall1, wall2 = statistics.median(walls[1]), statistics.median(walls[2])
    cpu1, cpu2 = statistics.median(cpus[1]), statistics.median(cpus[2])

    import pandas as pd

    def identical(df: Any) -> bool:
        try:
            pd.testing.assert_frame_equal(ref, df, check_exact=True)
        except AssertionError:
            return False
        return True

    res = {
        "scenario": args.scenario,
        "camera": args.camera or "default",
        "n": args.n,
        "seed": args.seed,
        "chunk_size": args.chunk_size,
        "repeats": args.repeat,
        "in_process_2_threads_runs_per_s": args.n / wall_in_process,
        "dask_1_worker_runs_per_s": args.n / wall1,
        "dask_2_workers_runs_per_s": args.n / wall2,
        "throughput_ratio_2_vs_1": wall1 / wall2,
        "throughput_ratio_2_vs_1_per_repeat": [a / b for a, b in zip(walls[1], walls[2])],
        "dask_1_worker_wall_s": walls[1],
        "dask_2_workers_wall_s": walls[2],
        "dask_1_worker_cpu_s_per_run": cpu1 / args.n,
        "dask_2_workers_cpu_s_per_run": cpu2 / args.n,
        "dask_1_worker_cpu_utilisation": cpu1 / wall1,
        "dask_2_workers_cpu_utilisation": cpu2 / wall2,
        "identical_to_in_process_1_worker": all(identical(d) for d in rows[1]),
        "identical_to_in_process_2_workers": all(identical(d) for d in rows[2]),
        "successes": int(ref["success"].sum()),
        "load_average_before": load_before,
        "load_average_after": load_after,
        "cores": os.cpu_count(),
    }
    for k, v in res.items():
        print(f"{k:40s} {v:.3f}" if isinstance(v, float) else f"{k:40s} {v}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)
    return res


if __name__ == "__main__":
    main()
