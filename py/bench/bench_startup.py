"""Start-up cost of the quadd binary — a benchmark, not a test (issue 27).

    python py/bench/bench_startup.py [--quadd DIR] [--baseline DIR] [--repeat 30]

For each binary directory (``--quadd``, default ``target/release``; ``--baseline`` optional: an
older build's directory holding its ``quadd`` and ``quadd-main``), interleaved run by run so a
load change hits both alike, it measures the median wall time of:

* ``quadd --print-config`` (the shortest command: start, parse the defaults, print, exit);
* ``quadd --sim --scenario hover --duration 0.005`` (start-up, one tick, the log and the
  summary finished: an upper bound of start-to-first-tick);
* the number of shared libraries ``quadd-main`` loads (``ldd``).

Goals: ``--print-config`` <= 30 ms, signal handlers <= 10 ms after exec. The second is measured
with strace's seccomp filter (only the two traced calls stop, so the loading runs at full speed;
plain strace and ``LD_DEBUG=statistics`` mis-measure it): the time from ``execve`` to the first
``rt_sigaction(SIGINT``, which quadd-main makes first thing in ``main``::

    strace -f --seccomp-bpf -e trace=execve,rt_sigaction -ttt -o st.txt target/release/quadd --print-config
 The load average is
printed beside the figures: this machine is shared.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import tempfile
import time


def wall(cmd: list[str], cwd: str) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
    return time.perf_counter() - t0


def libraries(main: str) -> int:
    out = subprocess.run(["ldd", main], capture_output=True, text=True, check=True).stdout
    return sum(1 for line in out.splitlines() if line.strip())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quadd", default="target/release")
    ap.add_argument("--baseline")
    ap.add_argument("--repeat", type=int, default=30)
    a = ap.parse_args()
    builds = {"this build": os.path.abspath(a.quadd)}
    if a.baseline:
        builds["baseline"] = os.path.abspath(a.baseline)
    samples: dict[str, dict[str, list[float]]] = {
        k: {"print": [], "sim": []} for k in builds
    }
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(a.repeat):
            for name, d in builds.items():
                q = os.path.join(d, "quadd")
                s = samples[name]
                s["print"].append(wall([q, "--print-config"], tmp))
                s["sim"].append(wall([q, "--sim", "--scenario", "hover", "--duration", "0.005",
                                      "--log", "x.mcap"], tmp))
    load1 = os.getloadavg()
    print(f"load average before {load0[0]:.2f}, after {load1[0]:.2f}; {a.repeat} runs each, medians")
    print(f"{'build':12} {'libs':>5} {'--print-config':>15} {'--sim 1 tick':>13}")
    for name, d in builds.items():
        s = samples[name]
        print(f"{name:12} {libraries(os.path.join(d, 'quadd-main')):5d} "
              f"{1e3 * statistics.median(s['print']):12.1f} ms {1e3 * statistics.median(s['sim']):10.1f} ms")
    if a.baseline:
        r = statistics.median(samples["baseline"]["print"]) / statistics.median(samples["this build"]["print"])
        print(f"--print-config: {r:.1f}x faster than the baseline")


if __name__ == "__main__":
    main()
