"""Wall and CPU seconds per rendered landing (`quadd --sim`, the default scenario), two builds
interleaved.

    python py/bench/bench_sim_landing.py BASE/quadd NEW/quadd [--runs 5] [--seed 1]

Each run flies the default landing (rendered camera, lockstep, as fast as possible) with each
binary in turn; the wall time is the process's, the CPU time user + system of it and its
threads (wait4's rusage). Prints per-run figures, the medians and the load average before and
after (the machine is shared: read the figures beside it), and checks that both builds flew the
same landing: the run summaries (`--summary`) equal in every field except the wall-clock ones
(compute and loop timing, deadline misses, real-time factor, log timing and path).
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# Fields of the summary measured on the wall clock (they differ from run to run).
CLOCK = {"compute_us", "deadline_misses", "realtime_factor", "wall_time_s", "log", "start_latency_us"}


def run(binary, d, name, seed):
    log, summary = d / f"{name}.mcap", d / f"{name}.json"
    args = [binary, "--sim", "--seed", str(seed), "--log", str(log), "--summary", str(summary)]
    t0 = time.perf_counter()
    p = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, status, ru = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status) != 0:
        sys.exit(f"{' '.join(args)} failed: {status}")
    s = json.loads(summary.read_text())
    return wall, ru.ru_utime + ru.ru_stime, {k: v for k, v in s.items() if k not in CLOCK}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("base")
    ap.add_argument("new")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    print(f"load average {open('/proc/loadavg').read().strip()}")
    res = {"base": [], "new": []}
    rows = {}
    with tempfile.TemporaryDirectory(prefix="bench-landing-") as d:
        d = Path(d)
        for i in range(a.runs):
            for name, binary in (("base", a.base), ("new", a.new)):
                wall, cpu, row = run(binary, d, name, a.seed)
                res[name].append((wall, cpu))
                rows.setdefault(name, row)
                if row != rows[name]:
                    sys.exit(f"{name}: run {i + 1} flew a different landing than run 1")
                print(f"run {i + 1} {name:4}  wall {wall:6.3f} s  cpu {cpu:6.3f} s", flush=True)
    print(f"load average after {open('/proc/loadavg').read().strip()}")
    med = {}
    for name in ("base", "new"):
        med[name] = [statistics.median(r[k] for r in res[name]) for k in (0, 1)]
        print(f"median {name:4}  wall {med[name][0]:6.3f} s  cpu {med[name][1]:6.3f} s per landing")
    print(f"speed-up: wall {med['base'][0] / med['new'][0]:.2f}x, cpu {med['base'][1] / med['new'][1]:.2f}x")
    differ = sorted(k for k in rows["base"].keys() | rows["new"].keys() if rows["base"].get(k) != rows["new"].get(k))
    if differ:
        sys.exit(f"the builds flew different landings: {differ}")
    print(f"same landing in both builds (every summary field but the clock's: {len(rows['new'])} fields)")


if __name__ == "__main__":
    main()
