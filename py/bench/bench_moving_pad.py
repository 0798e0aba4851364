"""The moving-pad figures of issue 26, measured — a benchmark, not a test. Each case flies the
same n landings (seed 2600 by default; the tests use seeds 21-65) from a start up to 1 m off the
pad's path, no wind; the pad drives at the case's velocity and passes the start at 6 s.

Run: nice .venv/bin/python py/bench/bench_moving_pad.py [--n 100] [--seed 2600]
        [--camera projected|rendered] [--only N,E] [--before PATH] [--json out.json]

Cases: a still pad (the regression check), 1 m/s north, east, south, west and north-east (goal:
>= 98 % landed, p95 <= 5 cm relative to the pad at touchdown) and 2 m/s east and north-east
(reported). "Landed" is the mission's success rule (on the pad, no land-in-place, no estimator
failsafe); the touchdown error is measured relative to the pad at touchdown.

``--before PATH`` runs every case a second time on another build of quadrs (a directory to put
first on ``sys.path`` in a subprocess, e.g. a copy of ``py/python`` holding an older
``_quadrs.abi3.so``), interleaved case by case with this one, and prints both rows.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time

import numpy as np

S2 = math.sqrt(0.5)
CASES = [
    ("still", [0.0, 0.0]),
    ("1 m/s N", [1.0, 0.0]),
    ("1 m/s E", [0.0, 1.0]),
    ("1 m/s S", [-1.0, 0.0]),
    ("1 m/s W", [0.0, -1.0]),
    ("1 m/s NE", [S2, S2]),
    ("2 m/s E", [0.0, 2.0]),
    ("2 m/s NE", [2.0 * S2, 2.0 * S2]),
]


def measure(velocity: list[float], n: int, seed: int, camera: str) -> dict:
    import quadrs

    t0 = time.perf_counter()
    r = quadrs.monte_carlo("landing", n, seed=seed, workers=2, camera=camera, pad_velocity=velocity)
    ok = r["success"].astype(bool).to_numpy()
    err = r["touchdown_error_m"].to_numpy()

    def pct(q: float) -> float:
        return float(np.nanpercentile(err[ok], q)) if ok.any() else float("nan")

    return {
        "runs": int(len(ok)),
        "landed": int(ok.sum()),
        "p50_m": pct(50),
        "p95_m": pct(95),
        "max_m": float(np.nanmax(err[ok])) if ok.any() else float("nan"),
        "wall_s": time.perf_counter() - t0,
        "module": quadrs.__file__,
    }


def measure_elsewhere(path: str, velocity: list[float], n: int, seed: int, camera: str) -> dict:
    """The same measurement in a subprocess with `path` first on sys.path (another build)."""
    code = (
        f"import sys, json; sys.path.insert(0, {path!r}); sys.path.insert(1, {__file__.rsplit('/', 1)[0]!r});"
        "import bench_moving_pad as b;"
        f"print(json.dumps(b.measure({velocity!r}, {n}, {seed}, {camera!r})))"
    )
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def row(name: str, tag: str, s: dict) -> str:
    return (
        f"{name:9s} {tag:6s} landed {s['landed']:3d}/{s['runs']}  p50 {s['p50_m'] * 100:5.2f}  "
        f"p95 {s['p95_m'] * 100:5.2f}  max {s['max_m'] * 100:5.2f} cm  ({s['wall_s']:.0f} s)"
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--seed", type=int, default=2600)
    ap.add_argument("--camera", default="projected", help='"projected" (fast) or "rendered" (the reference)')
    ap.add_argument("--only", help="comma-separated case names, e.g. '1 m/s E,still'")
    ap.add_argument("--before", help="a quadrs package directory of another build, run interleaved")
    ap.add_argument("--json")
    args = ap.parse_args()
    with open("/proc/loadavg") as f:
        print("load average:", f.read().split()[:3], flush=True)
    out = {}
    for name, v in CASES:
        if args.only and name not in args.only.split(","):
            continue
        if args.before:
            b = measure_elsewhere(args.before, v, args.n, args.seed, args.camera)
            print(row(name, "before", b), flush=True)
            out.setdefault(name, {})["before"] = b
        a = measure(v, args.n, args.seed, args.camera)
        print(row(name, "after" if args.before else "", a), flush=True)
        out.setdefault(name, {})["after"] = a
    with open("/proc/loadavg") as f:
        print("load average:", f.read().split()[:3], flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
