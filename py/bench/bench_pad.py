"""The figures of issue 16 (heading-aligned touchdown, moving pad), measured — a benchmark, not
a test. Seeds are the campaign seed 1600 (the tests use seeds 21–41); each case flies the same
n runs (start offsets up to 1 m, no wind).

Run: nice .venv/bin/python py/bench/bench_pad.py [--n 100] [--seed 1600] [--json out.json]

* calm still pad (the regression check: issue 8's figure was 100/100, p95 0.81 cm at seed 0 —
  also measured here at seed 0);
* pad turned 0.7 rad (pad_yaw=0.7): target 100 % land, heading error <= 2 deg, p95 <= 5 cm;
* pad moving at 0.5 m/s (pad_velocity=[0.5, 0]): target >= 95 % land on it, p95 <= 10 cm;
* pad moving at 1 m/s (reported);
* the board's large marker hidden through the descent: target 100 % land.

"Landed on it" = the mission's success rule (landed on the pad, no land-in-place, no estimator
failsafe) and the touchdown within the case's bound of the pad's origin at touchdown.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

import quadrs


def arrays(r):
    return r if isinstance(r, dict) else {k: r[k].to_numpy() for k in r.columns}


def stats(r: dict, bound_m: float) -> dict:
    ok = r["success"].astype(bool)
    err = r["touchdown_error_m"]
    yaw = np.abs(r["touchdown_yaw_error_rad"])
    on = ok & (err <= bound_m)

    def pct(x, q):
        return float(np.nanpercentile(x[ok], q)) if ok.any() else float("nan")

    return {
        "runs": int(len(ok)),
        "success": int(ok.sum()),
        "landed_within_bound": int(on.sum()),
        "bound_m": bound_m,
        "error_p50_m": pct(err, 50),
        "error_p95_m": pct(err, 95),
        "error_max_m": float(np.nanmax(err[ok])) if ok.any() else float("nan"),
        "heading_error_p50_deg": float(np.degrees(pct(yaw, 50))),
        "heading_error_p95_deg": float(np.degrees(pct(yaw, 95))),
        "heading_error_max_deg": float(np.degrees(np.nanmax(yaw[ok]))) if ok.any() else float("nan"),
        "speed_p95_m_s": pct(r["touchdown_speed"], 95),
        "failed_seeds": [int(s) for s in r["seed"][~on]],
    }


CASES = [
    ("calm_still_pad_seed0", {}, 0.05, 0),
    ("calm_still_pad", {}, 0.05, None),
    ("pad_yaw_0.7", {"pad_yaw": 0.7}, 0.05, None),
    ("pad_velocity_0.5", {"pad_velocity": [0.5, 0.0]}, 0.10, None),
    ("pad_velocity_1.0", {"pad_velocity": [1.0, 0.0]}, 0.10, None),
    # The board's large marker covered through the descent (below 1.6 m of camera height).
    ("hidden_large_marker", {"hidden_markers": [0], "hidden_markers_below": 1.6}, 0.05, None),
]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--seed", type=int, default=1600)
    ap.add_argument("--json")
    ap.add_argument("--only", help="comma-separated case names")
    ap.add_argument("--camera", default="rendered", help='"rendered" (the reference) or "projected"')
    args = ap.parse_args()
    out = {}
    for name, over, bound, seed in CASES:
        if args.only and name not in args.only.split(","):
            continue
        t0 = time.perf_counter()
        r = arrays(quadrs.monte_carlo("landing", args.n, seed=args.seed if seed is None else seed, camera=args.camera, **over))
        s = stats(r, bound)
        s["wall_s"] = time.perf_counter() - t0
        s["overrides"] = over
        out[name] = s
        print(
            f"{name:22s} success {s['success']}/{s['runs']}, within {bound * 100:.0f} cm "
            f"{s['landed_within_bound']}/{s['runs']}, error p50 {s['error_p50_m'] * 100:.2f} cm "
            f"p95 {s['error_p95_m'] * 100:.2f} cm max {s['error_max_m'] * 100:.2f} cm, heading "
            f"p50 {s['heading_error_p50_deg']:.2f} p95 {s['heading_error_p95_deg']:.2f} max "
            f"{s['heading_error_max_deg']:.2f} deg ({s['wall_s']:.0f} s)",
            flush=True,
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
