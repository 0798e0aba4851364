"""The batched plant's figure of issue 15, measured — a benchmark, not a test.

Run: python py/bench/bench_batch.py [--n 4096] [--repeats 21] [--json out.json]

At n vehicles, one RK4 step of eq. (13) (1 ms, u and M held) for every vehicle per call:

* ``quadrs.BatchSimulator`` on one thread and with ``threads=None`` (all cores; one thread per
  1024 vehicles at most), the Python call included (input copies, the new (n, 12) array); rows
  are bit for bit ``Simulator``'s;
* a vectorized numpy RK4 of the same model (the same eq. (13), whole-array operations);
* ``quadrs.Simulator`` stepped once per vehicle from Python (for scale).

Each figure is the median over ``--repeats`` samples of vehicle-steps per second; all are
measured in the same run, so the ratios compare like with like on a shared, noisy machine.
Target: >= 20 M vehicle-steps/s for BatchSimulator at n = 4096.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import numpy as np

import quadrs


def numpy_rk4(x: np.ndarray, u: np.ndarray, m: np.ndarray, p: quadrs.Params, dt: float) -> np.ndarray:
    """One RK4 step of eq. (13) for all rows (n, 12), vectorized over the rows."""
    inv_m = 1.0 / p.m
    j = np.array([p.jx, p.jy, p.jz])

    def f(s: np.ndarray) -> np.ndarray:
        sf, cf = np.sin(s[:, 6]), np.cos(s[:, 6])
        st, ct = np.sin(s[:, 7]), np.cos(s[:, 7])
        sp, cp = np.sin(s[:, 8]), np.cos(s[:, 8])
        ta = -u * inv_m
        w = s[:, 9:12]
        p_, q, r = w[:, 0], w[:, 1], w[:, 2]
        tan = st / ct
        d = np.empty_like(s)
        d[:, 0:3] = s[:, 3:6]
        d[:, 3] = (cp * st * cf + sf * sp) * ta
        d[:, 4] = (-sf * cp + st * cf * sp) * ta
        d[:, 5] = ct * cf * ta + p.g
        d[:, 6] = p_ + sf * tan * q + cf * tan * r
        d[:, 7] = cf * q - sf * r
        d[:, 8] = (sf * q + cf * r) / ct
        jw = w * j
        d[:, 9:12] = (np.cross(jw, w) + m) / j
        return d

    k1 = f(x)
    k2 = f(x + (0.5 * dt) * k1)
    k3 = f(x + (0.5 * dt) * k2)
    k4 = f(x + dt * k3)
    return x + (dt / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)


def rate(fn, vehicle_steps: int) -> tuple[float, float]:
    """Vehicle-steps per second of one call of `fn`: per wall-clock second and per CPU second of
    this process (on a shared machine the second shows what a core does while it runs us)."""
    t0, c0 = time.perf_counter(), time.process_time()
    fn()
    return vehicle_steps / (time.perf_counter() - t0), vehicle_steps / (time.process_time() - c0)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=4096, help="vehicles")
    ap.add_argument("--repeats", type=int, default=21, help="timed samples per figure")
    ap.add_argument("--json", help="also write the results here")
    args = ap.parse_args()
    n, dt = args.n, 1e-3
    p = quadrs.Params()
    rng = np.random.default_rng(4096)
    x0 = rng.uniform(-0.5, 0.5, (n, 12))
    u = rng.uniform(7.0, 9.0, n)
    m = rng.uniform(-0.01, 0.01, (n, 3))

    batch_steps, numpy_steps, scalar_vehicles = 50, 5, 256

    def batch_run(sim: quadrs.BatchSimulator):
        def run() -> None:
            sim.reset(x0)
            for _ in range(batch_steps):
                sim.step(u, m)

        return run

    one = quadrs.BatchSimulator(n, params=p, dt=dt, threads=1)
    many = quadrs.BatchSimulator(n, params=p, dt=dt, threads=None)

    def numpy_run() -> None:
        x = x0
        for _ in range(numpy_steps):
            x = numpy_rk4(x, u, m, p, dt)

    sims = [quadrs.Simulator(params=p, dt=dt) for _ in range(scalar_vehicles)]

    def scalar_run() -> None:
        for i, s in enumerate(sims):
            s.reset(x0[i])
            s.step(u[i], m[i])

    # Interleave the figures so that load from other processes hits all of them alike.
    runs = {
        "batch_1_thread": (batch_run(one), n * batch_steps),
        "batch_all_threads": (batch_run(many), n * batch_steps),
        "numpy": (numpy_run, n * numpy_steps),
        "simulator": (scalar_run, scalar_vehicles),
    }
    samples: dict[str, list[float]] = {name: [] for name in runs}
    cpu_samples: dict[str, list[float]] = {name: [] for name in runs}
    for fn, _ in runs.values():
        fn()  # warm-up
    for _ in range(args.repeats):
        for name, (fn, work) in runs.items():
            wall, cpu = rate(fn, work)
            samples[name].append(wall)
            cpu_samples[name].append(cpu)
    med = {k: statistics.median(v) for k, v in samples.items()}
    med_cpu = {k: statistics.median(v) for k, v in cpu_samples.items()}

    # The same model: after 50 steps from the same start the two agree to rounding.
    one.reset(x0)
    x = x0
    for _ in range(50):
        x = numpy_rk4(x, u, m, p, dt)
        one.step(u, m)
    max_diff = float(np.max(np.abs(one.state - x)))

    result = {
        "n": n,
        "repeats": args.repeats,
        "cpus": os.cpu_count(),
        "threads_all": many.threads,
        "load_average_1min": os.getloadavg()[0],
        "median_vehicle_steps_per_s": med,
        "median_vehicle_steps_per_cpu_s": med_cpu,
        "ratio_batch_1_thread_over_numpy": med["batch_1_thread"] / med["numpy"],
        "ratio_batch_all_threads_over_numpy": med["batch_all_threads"] / med["numpy"],
        "ratio_batch_1_thread_over_simulator": med["batch_1_thread"] / med["simulator"],
        "max_abs_diff_batch_vs_numpy_after_50_steps": max_diff,
    }
    print(f"n = {n}, load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    print(f"medians of {args.repeats} samples, vehicle-steps per wall second (per CPU second):")
    print(f"  BatchSimulator, 1 thread        {med['batch_1_thread'] / 1e6:8.2f} M/s  ({med_cpu['batch_1_thread'] / 1e6:.2f})")
    print(f"  BatchSimulator, {many.threads} threads       {med['batch_all_threads'] / 1e6:8.2f} M/s  ({med_cpu['batch_all_threads'] / 1e6:.2f})")
    print(f"  numpy RK4 (vectorized)          {med['numpy'] / 1e6:8.2f} M/s  ({med_cpu['numpy'] / 1e6:.2f})")
    print(f"  Simulator, one call per vehicle {med['simulator'] / 1e6:8.2f} M/s  ({med_cpu['simulator'] / 1e6:.2f})")
    print(f"  ratio batch (1 thread) / numpy: {result['ratio_batch_1_thread_over_numpy']:.1f}x")
    print(f"  ratio batch (all) / numpy:      {result['ratio_batch_all_threads_over_numpy']:.1f}x")
    print(f"  max |batch - numpy| after 50 steps: {max_diff:.2e}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=2)


if __name__ == "__main__":
    main()
