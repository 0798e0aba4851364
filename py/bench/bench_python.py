"""Timing of the quadrs bindings against a plain numpy implementation of the same model.

Run: .venv/bin/python py/bench/bench_python.py [--quick]

Prints medians over repeated batches (these machines are shared and noisy; ratios are measured
in the same run). Targets (issue 4): deriv <= 3 us, Simulator.step <= 3 us, run_scenario
("example3") <= 50 ms, Simulator >= 10x and run_scenario >= 500x a numpy RK4, and a monte_carlo
speed-up >= 1.8x from 1 to 2 workers.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

import numpy as np

import quadrs

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
from conftest import paper_deriv  # noqa: E402


def median_time(fn, number: int, repeat: int) -> float:
    """Median seconds per call of fn over `repeat` batches of `number` calls."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number)
    return statistics.median(times)


def numpy_rk4_step(x: np.ndarray, u: float, m: np.ndarray, p, dt: float) -> np.ndarray:
    k1 = paper_deriv(x, u, m, p)
    k2 = paper_deriv(x + 0.5 * dt * k1, u, m, p)
    k3 = paper_deriv(x + 0.5 * dt * k2, u, m, p)
    k4 = paper_deriv(x + dt * k3, u, m, p)
    return x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer repetitions")
    ap.add_argument("--json", help="also write the results to this file")
    args = ap.parse_args()
    rep = 3 if args.quick else 7
    p = quadrs.Params()
    x = np.array([0.1, -0.2, -1.5, 0.3, 0.1, -0.05, 0.2, -0.1, 0.4, 0.5, -0.3, 0.1])
    m = np.array([0.01, -0.02, 0.001])
    u = 8.0
    res: dict[str, float] = {}

    res["deriv_us"] = 1e6 * median_time(lambda: quadrs.deriv(x, u, m), 20000, rep)
    res["numpy_deriv_us"] = 1e6 * median_time(lambda: paper_deriv(x, u, m, p), 2000, rep)

    sim = quadrs.Simulator(dt=1e-3)
    sim.reset(x)
    res["simulator_step_us"] = 1e6 * median_time(lambda: sim.step(u, m), 20000, rep)
    res["numpy_rk4_step_us"] = 1e6 * median_time(lambda: numpy_rk4_step(x, u, m, p, 1e-3), 500, rep)
    res["simulator_speedup_vs_numpy"] = res["numpy_rk4_step_us"] / res["simulator_step_us"]

    if hasattr(quadrs, "run_scenario"):
        res["run_scenario_example3_ms"] = 1e3 * median_time(lambda: quadrs.run_scenario("example3"), 1, rep)
        # The same closed loop in plain numpy: Lemma 1 + Lemma 2 (Table 1 gains) inside a
        # fixed-step RK4. The stiff attitude pole (B/J = 3e4 1/s) keeps RK4 stable only for
        # h < 2.785 / 3e4 = 9.3e-5 s, so h = 5e-5 s: 4e5 steps for 20 s. Time 2000 of them
        # and scale (the whole run would take minutes).
        def law(x: np.ndarray) -> tuple[float, np.ndarray]:
            phi, th = x[6], x[7]
            L = np.array(
                [
                    [1.0, np.sin(phi) * np.tan(th), np.cos(phi) * np.tan(th)],
                    [0.0, np.cos(phi), -np.sin(phi)],
                    [0.0, np.sin(phi) / np.cos(th), np.cos(phi) / np.cos(th)],
                ]
            )
            m = -(L.T @ (180.0 * x[6:9]) + 240.0 * x[9:12])
            u = p.m * (p.g + 4.0 * x[2] + 4.0 * x[5]) / (np.cos(th) * np.cos(phi))
            return u, m

        def f(x: np.ndarray) -> np.ndarray:
            u, m = law(x)
            return paper_deriv(x, u, m, p)

        h, n = 5e-5, 2000
        xx = np.zeros(12)
        xx[6:8] = [0.3, -0.3]
        t0 = time.perf_counter()
        for _ in range(n):
            k1 = f(xx)
            k2 = f(xx + 0.5 * h * k1)
            k3 = f(xx + 0.5 * h * k2)
            k4 = f(xx + h * k3)
            xx = xx + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        per_step = (time.perf_counter() - t0) / n
        res["numpy_example3_estimate_ms"] = 1e3 * per_step * (20.0 / h)
        res["run_scenario_speedup_vs_numpy"] = res["numpy_example3_estimate_ms"] / res["run_scenario_example3_ms"]

    if hasattr(quadrs, "monte_carlo"):
        nmc = 200 if args.quick else 1000
        walls = {}
        for workers in (1, 2):
            t0 = time.perf_counter()
            quadrs.monte_carlo("example3", nmc, seed=1, workers=workers, progress=False)
            walls[workers] = time.perf_counter() - t0
        res["monte_carlo_n"] = nmc
        res["monte_carlo_wall_1_worker_s"] = walls[1]
        res["monte_carlo_wall_2_workers_s"] = walls[2]
        res["monte_carlo_runs_per_s_2_workers"] = nmc / walls[2]
        res["monte_carlo_speedup_1_to_2"] = walls[1] / walls[2]

    for k, v in res.items():
        print(f"{k:40s} {v:12.3f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)


if __name__ == "__main__":
    main()
