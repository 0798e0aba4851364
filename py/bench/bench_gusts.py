"""Issue 16's strong-gust figure, measured — a benchmark, not a test.

Run: .venv/bin/python py/bench/bench_gusts.py [--n 100] [--peaks 0,1,2,3,4] [--seed 1000]
     [--json out.json]

For each gust peak [m/s] (`gust_peak`: seeded 1 − cos gusts of 1.5 s about every 4 s, peaks
0.5–1 times the value in random directions), ``n`` seeded landings (start offsets up to 1 m,
rendered camera) with the mode-2 gust feed-forward on (the default) and, with ``--compare``,
off (``controller.gust_feedforward_limit_m_s2 = 0``): success rate, touchdown error p50/p95/max.
Targets (issue 16): at 3 m/s >= 95 % land, p95 <= 10 cm. Seeds from 1000 on are not used by
the tests.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

import quadrs

OFF = {"controller": {"gust_feedforward_limit_m_s2": 0.0}}


def stats(df) -> dict:
    ok = df["success"].to_numpy(dtype=bool)
    err = df["touchdown_error_m"].to_numpy(dtype=float)
    return {
        "runs": int(len(ok)),
        "landed": int(ok.sum()),
        "error_p50_m": float(np.nanpercentile(err[ok], 50)) if ok.any() else float("nan"),
        "error_p95_m": float(np.nanpercentile(err[ok], 95)) if ok.any() else float("nan"),
        "error_max_m": float(np.nanmax(err[ok])) if ok.any() else float("nan"),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=100, help="landings per gust peak")
    ap.add_argument("--peaks", default="0,1,2,3,4", help="gust peaks [m/s], comma-separated")
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--compare", action="store_true", help="also fly with the feed-forward off")
    ap.add_argument("--json", help="also write the results here")
    args = ap.parse_args()
    peaks = [float(p) for p in args.peaks.split(",")]
    out: dict = {"n": args.n, "seed": args.seed, "rows": []}
    variants = [("on", None)] + ([("off", OFF)] if args.compare else [])
    print(f"{'gust peak':>9}  {'feed-fwd':>8}  {'landed':>7}  {'p50 cm':>6}  {'p95 cm':>6}  {'max cm':>6}  wall s")
    for g in peaks:
        for name, cfg in variants:
            t0 = time.perf_counter()
            df = quadrs.monte_carlo(
                "landing", args.n, seed=args.seed, config=cfg, gust_peak=g, progress=False
            )
            s = stats(df) | {"gust_peak_m_s": g, "feedforward": name, "wall_s": time.perf_counter() - t0}
            out["rows"].append(s)
            print(
                f"{g:9.1f}  {name:>8}  {s['landed']:3d}/{s['runs']:<3d}  {100 * s['error_p50_m']:6.2f}  "
                f"{100 * s['error_p95_m']:6.2f}  {100 * s['error_max_m']:6.2f}  {s['wall_s']:6.0f}",
                flush=True,
            )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
