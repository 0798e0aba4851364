"""Projected-camera landing campaigns of two (or more) quadrs builds, interleaved in one run.

    python py/bench/bench_landing_campaign.py --build before=OLD/py/python \\
        --build after=py/python [--n 100] [--seed 424242] [--workers 2] [--repeats 3] [--json FILE]

Each repeat runs ``quadrs.monte_carlo("landing", n, seed=seed, workers=workers,
camera="projected")`` once per build, in that order, each in a fresh interpreter whose
``PYTHONPATH`` is the build's package directory (so the builds never share a process, and a load
change on this shared machine hits all of them alike). It prints, per build, the median
landings/s over the repeats (and each repeat's), the ratio to the first build, the same from the
campaign's CPU time (``n · workers / CPU s``: the rate on ``workers`` cores of its own, which a
loaded machine inflates far less than the wall time), the load average
before and after, and the campaign's statistics — landed (``success``) count, touchdown error
p50/p95 over the successful runs — with whether the rows equal the first build's bit for bit,
and if not, how many rows differ and by how much.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from typing import Any

CHILD = r"""
import json, resource, sys, time
import numpy as np
import quadrs
n, seed, workers, out = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
quadrs.monte_carlo("landing", 2, seed=seed, workers=workers, progress=False, camera="projected")
def cpu():
    u = resource.getrusage(resource.RUSAGE_SELF)
    return u.ru_utime + u.ru_stime
c0, t0 = cpu(), time.perf_counter()
r = quadrs.monte_carlo("landing", n, seed=seed, workers=workers, progress=False, camera="projected")
wall, cpu_s = time.perf_counter() - t0, cpu() - c0
cols = {k: [v.item() if hasattr(v, "item") else v for v in np.asarray(r[k]).tolist()] for k in r}
json.dump({"wall_s": wall, "cpu_s": cpu_s, "module": quadrs.__file__, "rows": cols}, open(out, "w"))
"""


def run_build(path: str, n: int, seed: int, workers: int) -> dict[str, Any]:
    with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as f:
        out = f.name
    env = dict(os.environ, PYTHONPATH=os.path.abspath(path))
    subprocess.run(
        [sys.executable, "-c", CHILD, str(n), str(seed), str(workers), out], env=env, check=True
    )
    with open(out) as f:
        res = json.load(f)
    os.unlink(out)
    return res


def stats(rows: dict[str, list[Any]]) -> dict[str, Any]:
    import numpy as np

    ok = np.array([bool(v) for v in rows["success"]])
    err = np.array([float(v) for v in rows["touchdown_error_m"]])
    good = err[ok]
    return {
        "runs": int(ok.size),
        "landed": int(ok.sum()),
        "error_p50_m": float(np.percentile(good, 50)) if good.size else float("nan"),
        "error_p95_m": float(np.percentile(good, 95)) if good.size else float("nan"),
    }


def compare(a: dict[str, list[Any]], b: dict[str, list[Any]]) -> dict[str, Any]:
    """Rows of ``b`` against ``a``: equal bit for bit, or the differing rows and the largest
    touchdown-error difference [m]."""
    import numpy as np

    n = len(a["run"])
    differing = []
    for i in range(n):
        if any(
            (a[k][i] != b[k][i]) and not (isinstance(a[k][i], float) and np.isnan(a[k][i]) and np.isnan(b[k][i]))
            for k in a
        ):
            differing.append(i)
    d_err = [abs(float(a["touchdown_error_m"][i]) - float(b["touchdown_error_m"][i])) for i in differing]
    return {
        "identical": not differing,
        "differing_rows": len(differing),
        "success_flips": sum(bool(a["success"][i]) != bool(b["success"][i]) for i in differing),
        "max_touchdown_error_diff_m": max(d_err) if d_err else 0.0,
    }


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--build", action="append", required=True, help="NAME=PYTHONPATH (repeatable)")
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--seed", type=int, default=424242)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", help="also write the results here")
    args = ap.parse_args(argv)
    builds = [b.split("=", 1) for b in args.build]

    load_before = os.getloadavg()
    rates: dict[str, list[float]] = {name: [] for name, _ in builds}
    cpu_rates: dict[str, list[float]] = {name: [] for name, _ in builds}
    rows: dict[str, dict[str, list[Any]]] = {}
    modules: dict[str, str] = {}
    for _ in range(args.repeats):
        for name, path in builds:
            res = run_build(path, args.n, args.seed, args.workers)
            rates[name].append(args.n / res["wall_s"])
            # Landings per second of `workers` cores given to the campaign alone: CPU time is
            # what a loaded, shared machine does not inflate (much).
            cpu_rates[name].append(args.n * args.workers / res["cpu_s"])
            rows[name] = res["rows"]
            modules[name] = res["module"]
    load_after = os.getloadavg()

    first = builds[0][0]
    out: dict[str, Any] = {
        "n": args.n,
        "seed": args.seed,
        "workers": args.workers,
        "load_before": load_before,
        "load_after": load_after,
        "builds": {},
    }
    for name, _ in builds:
        med = statistics.median(rates[name])
        out["builds"][name] = {
            "module": modules[name],
            "landings_per_s_median": med,
            "landings_per_s": rates[name],
            "ratio_to_first": med / statistics.median(rates[first]),
            "cpu_landings_per_s_median": statistics.median(cpu_rates[name]),
            "cpu_landings_per_s": cpu_rates[name],
            "cpu_ratio_to_first": statistics.median(cpu_rates[name]) / statistics.median(cpu_rates[first]),
            "stats": stats(rows[name]),
            "rows_vs_first": compare(rows[first], rows[name]),
        }
    print(f"load average before {load_before}, after {load_after}")
    for name, b in out["builds"].items():
        s = b["stats"]
        print(
            f"{name:>8}: {b['landings_per_s_median']:7.1f} landings/s (median of "
            f"{', '.join(f'{r:.1f}' for r in b['landings_per_s'])}), x{b['ratio_to_first']:.2f}; "
            f"CPU: {b['cpu_landings_per_s_median']:.1f} landings/s of {args.workers} cores (median of "
            f"{', '.join(f'{r:.1f}' for r in b['cpu_landings_per_s'])}), x{b['cpu_ratio_to_first']:.2f}; "
            f"landed {s['landed']}/{s['runs']}, p50 {s['error_p50_m'] * 100:.2f} cm, "
            f"p95 {s['error_p95_m'] * 100:.2f} cm; rows vs {first}: {b['rows_vs_first']}"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return out


if __name__ == "__main__":
    main()
