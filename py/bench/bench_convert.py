"""`quadd convert` throughput, two builds interleaved, on a ≈ 100 MB pymavlink tlog.

    .venv/bin/python py/bench/bench_convert.py BASE/quadd NEW/quadd [--runs 5] [--mb 100]

The tlog is the one `tests/e2e/tlog_check.py write` makes (pymavlink's encoders: MAVLink 1 and 2,
three systems, strings, arrays, NaN, a run of garbage), repeated to the size asked, as the
throughput note in crates/logtools/src/convert.rs describes. Each run converts it with each binary
in turn; MB/s is input bytes over wall time and over CPU time (user + system of the process and
its threads, from wait4's rusage). Prints per-run figures and the medians, with the load average
before and after (the machine is shared: read the figures beside it), and checks with the `mcap`
package's reader that both outputs hold the same messages in the same order: topic, schema,
sequence, log and publish time and the JSON bytes of every one (the chunking may differ).
"""

import argparse
import itertools
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def make_tlog(path, mb):
    unit = path.with_suffix(".unit.tlog")
    subprocess.run([sys.executable, str(ROOT / "tests/e2e/tlog_check.py"), "write", str(unit)], check=True)
    data = unit.read_bytes()
    path.write_bytes(data * max(1, round(mb * 1e6 / len(data))))
    unit.unlink()


def run(binary, tlog, out):
    t0 = time.perf_counter()
    p = subprocess.Popen([binary, "convert", str(tlog), "-o", str(out)], stdout=subprocess.DEVNULL)
    _, status, ru = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status) != 0:
        sys.exit(f"{binary} convert failed: {status}")
    return wall, ru.ru_utime + ru.ru_stime


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("base")
    ap.add_argument("new")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--mb", type=float, default=100.0)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-convert-") as d:
        d = Path(d)
        tlog = d / "big.tlog"
        make_tlog(tlog, a.mb)
        size = tlog.stat().st_size
        print(f"input {size / 1e6:.1f} MB; load average {open('/proc/loadavg').read().strip()}")
        res = {"base": [], "new": []}
        for i in range(a.runs):
            for name, binary in (("base", a.base), ("new", a.new)):
                wall, cpu = run(binary, tlog, d / f"{name}.mcap")
                res[name].append((wall, cpu))
                print(f"run {i + 1} {name:4}  wall {wall:6.3f} s  cpu {cpu:6.3f} s  "
                      f"{size / 1e6 / wall:6.1f} MB/s wall  {size / 1e6 / cpu:6.1f} MB/s cpu", flush=True)
        print(f"load average after {open('/proc/loadavg').read().strip()}")
        for name in ("base", "new"):
            w = statistics.median(r[0] for r in res[name])
            c = statistics.median(r[1] for r in res[name])
            print(f"median {name:4}  wall {w:6.3f} s  cpu {c:6.3f} s  "
                  f"{size / 1e6 / w:6.1f} MB/s wall  {size / 1e6 / c:6.1f} MB/s cpu")
        n = same_messages(d / "base.mcap", d / "new.mcap")
        print(f"outputs hold the same {n} messages (topic, schema, sequence, times, JSON bytes)")


def same_messages(a, b):
    """Number of messages, after checking that `a` and `b` hold the same ones in file order."""
    from mcap.reader import make_reader

    with open(a, "rb") as fa, open(b, "rb") as fb:
        ia = make_reader(fa).iter_messages(log_time_order=False)
        ib = make_reader(fb).iter_messages(log_time_order=False)
        n = 0
        for x, y in itertools.zip_longest(ia, ib):
            if x is None or y is None:
                sys.exit(f"message {n}: one file ends early")
            (sa, ca, ma), (sb, cb, mb) = x, y
            key_a = (ca.topic, sa.name, sa.data, ma.sequence, ma.log_time, ma.publish_time, ma.data)
            key_b = (cb.topic, sb.name, sb.data, mb.sequence, mb.log_time, mb.publish_time, mb.data)
            if key_a != key_b:
                sys.exit(f"message {n} differs: {key_a[:2]} {key_a[3:6]} vs {key_b[:2]} {key_b[3:6]}")
            n += 1
    return n


if __name__ == "__main__":
    main()
