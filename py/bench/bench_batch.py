"""The batched plant's figure of issue 15, measured — a benchmark, not a test.

Run: python py/bench/bench_batch.py [--n 4096] [--repeats 21] [--json out.json]
     python py/bench/bench_batch.py --build before=OLD/py/python --build after=py/python \
         [--rounds 5] [--repeats 5] [--n 4096]

At n vehicles, RK4 steps of eq. (13) (1 ms, u and M held) for every vehicle:

* ``quadrs.BatchSimulator`` on one thread and with ``threads=None`` (all cores; one thread per
  1024 vehicles at most), with ``steps=1`` (one plant step per call) and ``steps=5`` (five held
  plant steps per call: a 200 Hz control tick over the 1 kHz plant), the Python call included
  (input checks, the new (n, 12) array); rows are bit for bit ``Simulator``'s;
* a vectorized numpy RK4 of the same model (the same eq. (13), whole-array operations);
* ``quadrs.Simulator`` stepped once per vehicle from Python (for scale).

Each figure is the median over ``--repeats`` samples of vehicle-steps per second; all are
measured in the same run, interleaved, so the ratios compare like with like on a shared, noisy
machine. The load average is printed: on a 2-core machine any other load halves the 2-thread
figures. Target: >= 20 M vehicle-steps/s for BatchSimulator at n = 4096.

With ``--build NAME=PYTHONPATH`` (repeated) the script compares quadrs builds instead: each round
runs this script once per build, in that order, each in a fresh interpreter whose ``PYTHONPATH``
is the build's package directory (two builds cannot share a process), so load on the machine
hits every build alike; it prints per build and figure the median over the rounds of each
round's median, and the ratio to the first build.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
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


def busy_cpu_seconds() -> float | None:
    """CPU seconds all processes of the machine have spent busy (Linux /proc/stat), or None."""
    try:
        with open("/proc/stat") as f:
            fields = [int(v) for v in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0)  # idle + iowait
    return (sum(fields[:8]) - idle) / os.sysconf("SC_CLK_TCK")


def rate(fn, vehicle_steps: int) -> tuple[float, float]:
    """Vehicle-steps per second of one call of `fn`: per wall-clock second and per CPU second of
    this process (on a shared machine the second shows what a core does while it runs us)."""
    t0, c0 = time.perf_counter(), time.process_time()
    fn()
    return vehicle_steps / (time.perf_counter() - t0), vehicle_steps / (time.process_time() - c0)


def compare_builds(builds: list[list[str]], n: int, repeats: int, rounds: int) -> None:
    """Runs this script once per build per round (fresh interpreters, interleaved) and prints the
    median over the rounds of each figure's per-round median, per build."""
    med: dict[str, dict[str, list[float]]] = {name: {} for name, _ in builds}
    med_cpu: dict[str, dict[str, list[float]]] = {name: {} for name, _ in builds}
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(rounds):
            for name, path in builds:
                out = os.path.join(tmp, f"{name}-{r}.json")
                env = dict(os.environ, PYTHONPATH=os.path.abspath(path))
                cmd = [sys.executable, os.path.abspath(__file__), "--n", str(n), "--repeats", str(repeats), "--json", out]
                subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL)
                with open(out) as f:
                    res = json.load(f)
                for k, v in res["median_vehicle_steps_per_s"].items():
                    med[name].setdefault(k, []).append(v)
                for k, v in res["median_vehicle_steps_per_cpu_s"].items():
                    med_cpu[name].setdefault(k, []).append(v)
    load_after = os.getloadavg()[0]
    first = builds[0][0]
    print(f"n = {n}, {rounds} rounds x {repeats} repeats per build, load average {load_before:.2f} before / {load_after:.2f} after")
    for what, table in (("wall second", med), ("CPU second of the process", med_cpu)):
        print(f"median over rounds of the per-round medians, M vehicle-steps per {what} (ratio to {first}):")
        for k in table[first]:
            cells = []
            for name, _ in builds:
                v = statistics.median(table[name][k])
                cells.append(f"{name} {v / 1e6:7.2f} ({v / statistics.median(table[first][k]):4.2f}x)")
            print(f"  {k:28s} " + "   ".join(cells))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=4096, help="vehicles")
    ap.add_argument("--repeats", type=int, default=21, help="timed samples per figure")
    ap.add_argument("--json", help="also write the results here")
    ap.add_argument("--build", action="append", help="NAME=PYTHONPATH: compare builds, interleaved (repeatable)")
    ap.add_argument("--rounds", type=int, default=5, help="with --build: runs per build")
    args = ap.parse_args()
    if args.build:
        compare_builds([b.split("=", 1) for b in args.build], args.n, args.repeats, args.rounds)
        return
    n, dt = args.n, 1e-3
    p = quadrs.Params()
    rng = np.random.default_rng(4096)
    x0 = rng.uniform(-0.5, 0.5, (n, 12))
    u = rng.uniform(7.0, 9.0, n)
    m = rng.uniform(-0.01, 0.01, (n, 3))

    batch_steps, numpy_steps, scalar_vehicles = 50, 5, 256

    def batch_run(sim: quadrs.BatchSimulator, steps_per_call: int):
        def run() -> None:
            sim.reset(x0)
            for _ in range(batch_steps // steps_per_call):
                sim.step(u, m, steps=steps_per_call)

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
        "batch_1_thread": (batch_run(one, 1), n * batch_steps),
        "batch_all_threads": (batch_run(many, 1), n * batch_steps),
        "batch_1_thread_steps_5": (batch_run(one, 5), n * batch_steps),
        "batch_all_threads_steps_5": (batch_run(many, 5), n * batch_steps),
        "numpy": (numpy_run, n * numpy_steps),
        "simulator": (scalar_run, scalar_vehicles),
    }
    samples: dict[str, list[float]] = {name: [] for name in runs}
    cpu_samples: dict[str, list[float]] = {name: [] for name in runs}
    for fn, _ in runs.values():
        fn()  # warm-up
    load_before = os.getloadavg()[0]
    busy0, own0, wall0 = busy_cpu_seconds(), time.process_time(), time.perf_counter()
    for _ in range(args.repeats):
        for name, (fn, work) in runs.items():
            wall, cpu = rate(fn, work)
            samples[name].append(wall)
            cpu_samples[name].append(cpu)
    busy1, own1, wall1 = busy_cpu_seconds(), time.process_time(), time.perf_counter()
    # What the rest of the machine used while we measured, in cores on average.
    others_cores = None if busy0 is None or busy1 is None else max(0.0, (busy1 - busy0) - (own1 - own0)) / (wall1 - wall0)
    med = {k: statistics.median(v) for k, v in samples.items()}
    med_cpu = {k: statistics.median(v) for k, v in cpu_samples.items()}

    # The same model: after 50 steps from the same start the two agree to rounding, and five
    # held steps per call are bit for bit five single calls.
    one.reset(x0)
    many.reset(x0)
    x = x0
    for _ in range(10):
        for _ in range(5):
            x = numpy_rk4(x, u, m, p, dt)
            one.step(u, m)
        many.step(u, m, steps=5)
    max_diff = float(np.max(np.abs(one.state - x)))
    held_bit_exact = bool(np.array_equal(one.state.view(np.uint64), many.state.view(np.uint64)))

    load_after = os.getloadavg()[0]
    result = {
        "n": n,
        "repeats": args.repeats,
        "cpus": os.cpu_count(),
        "threads_all": many.threads,
        "load_average_1min_before": load_before,
        "load_average_1min_after": load_after,
        "other_processes_cores_during_measurement": others_cores,
        "measurement_wall_s": wall1 - wall0,
        "median_vehicle_steps_per_s": med,
        "median_vehicle_steps_per_cpu_s": med_cpu,
        "ratio_over_numpy": {k: v / med["numpy"] for k, v in med.items() if k.startswith("batch")},
        "ratio_over_simulator": {k: v / med["simulator"] for k, v in med.items() if k.startswith("batch")},
        "max_abs_diff_batch_vs_numpy_after_50_steps": max_diff,
        "steps_5_bit_exact_to_5_single_steps": held_bit_exact,
    }
    print(f"n = {n}, load average {load_before:.2f} before / {load_after:.2f} after, {os.cpu_count()} CPUs")
    if others_cores is not None:
        print(f"other processes used {others_cores:.2f} of {os.cpu_count()} cores on average during the {wall1 - wall0:.1f} s of measurement")
    print(f"medians of {args.repeats} samples, vehicle-steps per wall second (per CPU second), ratio to numpy:")
    labels = {
        "batch_1_thread": "BatchSimulator, 1 thread, steps=1",
        "batch_all_threads": f"BatchSimulator, {many.threads} threads, steps=1",
        "batch_1_thread_steps_5": "BatchSimulator, 1 thread, steps=5",
        "batch_all_threads_steps_5": f"BatchSimulator, {many.threads} threads, steps=5",
        "numpy": "numpy RK4 (vectorized)",
        "simulator": "Simulator, one call per vehicle",
    }
    for k, label in labels.items():
        print(f"  {label:38s} {med[k] / 1e6:8.2f} M/s  ({med_cpu[k] / 1e6:6.2f})  {med[k] / med['numpy']:7.1f}x")
    print(f"  max |batch - numpy| after 50 steps: {max_diff:.2e}; steps=5 bit-exact to 5 x steps=1: {held_bit_exact}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=2)


if __name__ == "__main__":
    main()
