"""Example 3 against scipy's Radau on the same closed loop — a benchmark, not a test (issue 27).

Run: python py/bench/bench_paper_scipy.py [--rounds 7] [--reps 5] [--baseline DIR] [--json out.json]

Times, interleaved round by round so every ratio compares like with like on a shared machine:

* scipy's ``solve_ivp(method="Radau")`` at rtol 1e-9, atol 1e-12 on the paper's closed loop as
  ``py/tests/test_paper_independent.py`` writes it (eq. (13), Lemma 1 and 2, the LQR of mode 2
  from t = 8 s, integrated in the four segments split at the pulse edges and the switch), with
  ``t_eval`` at the trace's 1 ms samples;
* ``quadrs.run_scenario("example3")`` (the pinned Example 3, rtol 1e-9) of the quadrs this
  interpreter imports (PYTHONPATH decides: put the build under test first);
* with ``--baseline DIR`` (an older build's package directory), the same call with that quadrs, in a
  child process (two builds of the native module cannot share one interpreter).

Each figure is the median over ``--rounds`` rounds, each round the median of ``--reps`` calls.
It prints the ratio scipy / quadrs for both builds, the largest difference of the trace from
scipy's solution (position [m], angles [rad]), and the load average beside the figures.
Target (issue 27): ratio >= 100 and position difference <= 1e-9 m.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

import numpy as np
from scipy.integrate import solve_ivp

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))

import quadrs  # noqa: E402
from test_paper_independent import TORQUE, _closed_loop, _hover_lqr  # noqa: E402

CHILD = """
import statistics, sys, time
import quadrs
reps = int(sys.argv[1])
quadrs.run_scenario("example3")
ts = []
for _ in range(reps):
    t0 = time.perf_counter()
    quadrs.run_scenario("example3")
    ts.append(time.perf_counter() - t0)
print(quadrs.__file__)
print(statistics.median(ts))
"""

SEGMENTS = [
    (0.0, 5.0, 1, np.zeros(3)),
    (5.0, 7.0, 1, TORQUE),
    (7.0, 8.0, 1, np.zeros(3)),
    (8.0, 20.0, 2, np.zeros(3)),
]


def scipy_example3(p, k_lqr: np.ndarray, t_samples: np.ndarray) -> np.ndarray:
    """scipy Radau's Example 3 at the samples (rows: samples, columns: the pinned state)."""
    x = np.zeros(12)
    ref_t, ref_x = [], []
    for t0, t1, mode, torque in SEGMENTS:
        ts = t_samples[(t_samples >= t0 - 1e-12) & (t_samples <= t1 + 1e-12)]
        sol = solve_ivp(_closed_loop(p, k_lqr, mode, torque), (t0, t1), x, method="Radau",
                        t_eval=ts, rtol=1e-9, atol=1e-12)
        if not sol.success:
            raise RuntimeError(sol.message)
        ref_t.append(sol.t)
        ref_x.append(sol.y.T)
        x = sol.y[:, -1]
    t = np.concatenate(ref_t)
    xs = np.concatenate(ref_x)
    _, first = np.unique(np.round(t * 1e6).astype(np.int64), return_index=True)
    return xs[first]


def child_time(pythonpath: str, reps: int) -> tuple[str, float]:
    env = dict(os.environ, PYTHONPATH=pythonpath)
    out = subprocess.run([sys.executable, "-c", CHILD, str(reps)], env=env, check=True,
                         capture_output=True, text=True).stdout.split()
    return out[0], float(out[1])


def own_time(reps: int) -> float:
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        quadrs.run_scenario("example3")
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--reps", type=int, default=5, help="quadrs calls per round")
    ap.add_argument("--baseline", help="an older build's quadrs package directory to time alongside")
    ap.add_argument("--json")
    args = ap.parse_args()

    p = quadrs.Params()
    k_lqr = _hover_lqr(p)
    tr = quadrs.run_scenario("example3")
    print(f"quadrs under test: {quadrs.__file__}")
    print(f"load average before: {open('/proc/loadavg').read().strip()}")

    ref = scipy_example3(p, k_lqr, tr.t)
    diff = {
        "position_m": float(np.abs(tr.state[:, 0:3] - ref[:, 0:3]).max()),
        "angles_rad": float(np.abs(tr.state[:, 6:9] - ref[:, 6:9]).max()),
    }

    scipy_s, new_s, base_s = [], [], []
    base_file = ""
    for _ in range(args.rounds):
        t0 = time.perf_counter()
        scipy_example3(p, k_lqr, tr.t)
        scipy_s.append(time.perf_counter() - t0)
        new_s.append(own_time(args.reps))
        if args.baseline:
            base_file, b = child_time(args.baseline, args.reps)
            base_s.append(b)
    load = open("/proc/loadavg").read().strip()

    res = {
        "scipy_radau_ms": 1e3 * statistics.median(scipy_s),
        "quadrs_ms": 1e3 * statistics.median(new_s),
        "difference_from_scipy": diff,
        "load_average_after": load,
        "baseline_module": base_file,
    }
    res["ratio_scipy_over_quadrs"] = res["scipy_radau_ms"] / res["quadrs_ms"]
    print(f"scipy Radau        {res['scipy_radau_ms']:9.2f} ms")
    print(f"quadrs (this)      {res['quadrs_ms']:9.2f} ms   ratio {res['ratio_scipy_over_quadrs']:7.1f}x")
    if base_s:
        res["baseline_ms"] = 1e3 * statistics.median(base_s)
        res["ratio_scipy_over_baseline"] = res["scipy_radau_ms"] / res["baseline_ms"]
        print(f"baseline module: {base_file}")
        print(f"quadrs (baseline)  {res['baseline_ms']:9.2f} ms   ratio {res['ratio_scipy_over_baseline']:7.1f}x")
    print(f"trace vs scipy: position {diff['position_m']:.3e} m, angles {diff['angles_rad']:.3e} rad")
    print(f"load average after: {load}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)


if __name__ == "__main__":
    main()
