"""The figures of issue 8 (vision-based hover and landing), measured — a benchmark, not a test.

Run: .venv/bin/python py/bench/bench_landing.py [--n 100] [--json out.json]

* Hover, paper-like sensors, no wind: position-error std in x, y, z over the hold (the paper's
  hardware: 1.81 / 1.48 / 8.47 cm).
* Landing, n seeded runs, start offsets up to 1 m, no wind: success rate, touchdown error p95
  (target <= 5 cm), touchdown speed p95 (target <= 0.3 m/s).
* The same with the gust profile on: success rate and error p95.
* Simulation speed: one 30 s landing run (camera rendering and detection included) on one
  core, as a multiple of real time.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

import quadrs


def arrays(r):
    return r if isinstance(r, dict) else {k: r[k].to_numpy() for k in r.columns}


def landing_stats(r: dict) -> dict:
    ok = r["success"]
    err = r["touchdown_error_m"]
    spd = r["touchdown_speed"]
    landed_on_marker = ok & (err <= 0.05)
    return {
        "runs": int(len(ok)),
        "landed": int(ok.sum()),
        "landed_within_5cm": int(landed_on_marker.sum()),
        "error_p50_m": float(np.nanpercentile(err[ok], 50)) if ok.any() else float("nan"),
        "error_p95_m": float(np.nanpercentile(err[ok], 95)) if ok.any() else float("nan"),
        "speed_p95_m_s": float(np.nanpercentile(spd[ok], 95)) if ok.any() else float("nan"),
        "failed_seeds": [int(s) for s in r["seed"][~landed_on_marker]],
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=100, help="landing runs per profile")
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--json", help="also write the results here")
    args = ap.parse_args()
    out: dict = {}

    t0 = time.perf_counter()
    tr = quadrs.run_scenario("landing", seed=1, duration=30.0)
    wall = time.perf_counter() - t0
    out["landing_30s_wall_s"] = wall
    out["landing_30s_x_real_time"] = tr.t[-1] / wall

    hov = [quadrs.run_scenario("hover", seed=s).metrics["hover_std_m"] for s in range(5)]
    out["hover_std_cm_per_seed"] = [[100 * v for v in h] for h in hov]
    out["hover_std_cm_worst"] = [100 * max(h[i] for h in hov) for i in range(3)]

    t0 = time.perf_counter()
    calm = arrays(quadrs.monte_carlo("landing", args.n, seed=args.seed, progress=False))
    out["landing_calm"] = landing_stats(calm)
    out["landing_calm"]["wall_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    gust = arrays(quadrs.monte_carlo("landing", args.n, seed=args.seed, gusts=True, progress=False))
    out["landing_gusts"] = landing_stats(gust)
    out["landing_gusts"]["wall_s"] = time.perf_counter() - t0

    print(json.dumps(out, indent=2))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
