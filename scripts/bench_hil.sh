#!/usr/bin/env bash
# The HIL landing figures (issue 12, docs/hardware.md "Figures"): `quadd --hardware PTY --camera
# URL` against `quadd emulate --pty --camera-port 0`, one real-time flight (~30 s) per command
# profile × autopilot × seed. The emulator is the configured autopilot (the same config file is
# given to both), so every combination is the integrator's setup of docs/hardware.md §10.
#
#   scripts/bench_hil.sh [--profiles "torque:generic attitude:px4 attitude:ardupilot"] [SEEDS...]
#   scripts/bench_hil.sh --profiles "landing-target:px4 landing-target:ardupilot"
#
# Default profiles: the three above, torque:generic first (the original figure: the default
# configuration); default seeds 1 2 3 4 5. The attitude profile gets `baud = 921600` (200 Hz
# SET_ATTITUDE_TARGET does not fit 115200; the pty ignores the baud rate). Prints one line per
# run — profile, autopilot, seed, quadd's exit code, the emulator's TRUE landed flag, touchdown
# error from the pad [cm] and speed [m/s] — then per combination: landed n/N, exit 0 n/N and the
# largest error. Run after `make build` (uses $CARGO_TARGET_DIR/release/quadd, else
# target/release/quadd; QUADD overrides). Exit 0 when every run landed with quadd exit 0.
set -euo pipefail
cd "$(dirname "$0")/.."
Q="${QUADD:-${CARGO_TARGET_DIR:-$PWD/target}/release/quadd}"
[ -x "$Q" ] || { echo "bench_hil.sh: no quadd binary at $Q (make build)" >&2; exit 2; }
profiles="torque:generic attitude:px4 attitude:ardupilot"
if [ "${1:-}" = "--profiles" ]; then
  [ $# -ge 2 ] || { echo "bench_hil.sh: --profiles needs a list" >&2; exit 2; }
  profiles=$2; shift 2
fi
seeds="${*:-1 2 3 4 5}"
for combo in $profiles; do
  case "$combo" in
    torque:generic | attitude:px4 | attitude:ardupilot | attitude:generic) ;;
    landing-target:px4 | landing-target:ardupilot) ;;
    *) echo "bench_hil.sh: unknown profile:autopilot '$combo' (quadd refuses torque on px4 and" \
         "ardupilot, and landing-target on generic)" >&2; exit 2 ;;
  esac
done
out=$(mktemp -d)
results="$out/results.tsv"
: > "$results"
printf '%-9s %-10s %4s  %4s  %-6s  %8s  %9s\n' profile autopilot seed exit landed error_cm speed_m_s
for combo in $profiles; do
  profile=${combo%%:*}; autopilot=${combo##*:}
  cfg="$out/$profile-$autopilot.toml"
  {
    echo "[link]"
    echo "profile = \"$profile\""
    echo "autopilot = \"$autopilot\""
    if [ "$profile" = attitude ]; then echo "baud = 921600"; fi
  } > "$cfg"
  for s in $seeds; do
    d="$out/$profile-$autopilot-$s"; mkdir -p "$d"; cd "$d"
    "$Q" emulate --pty --camera-port 0 --seed "$s" --config "$cfg" --summary emu.json \
      > emu.out 2>&1 &
    emu=$!
    for _ in $(seq 100); do [ -n "$(sed -n 2p emu.out)" ] && break; sleep 0.1; done
    dev=$(head -1 emu.out); url=$(sed -n 2p emu.out | awk '{print $2}')
    rc=0
    timeout 150 "$Q" --hardware "$dev" --camera "$url" --config "$cfg" --log hw.mcap \
      --summary hw.json --instance "hilbench_${profile//-/_}_${autopilot}_$s" > hw.out 2>&1 \
      || rc=$?
    kill -TERM "$emu" 2> /dev/null || true
    wait "$emu" || true
    python3 - "$profile" "$autopilot" "$s" "$rc" "$results" <<'PY'
import json, math, sys
profile, autopilot, seed, rc, results = sys.argv[1:]
try:
    s = json.load(open("emu.json"))
except (OSError, ValueError):
    s = {"landed": False, "touchdown": None}
t = s.get("touchdown") or {}
err = 100 * math.hypot(t.get("x", math.nan), t.get("y", math.nan))
speed = t.get("speed", math.nan)
print(f"{profile:<9} {autopilot:<10} {seed:>4}  {rc:>4}  {str(s['landed']):<6}  {err:8.2f}  "
      f"{speed:9.3f}", flush=True)
with open(results, "a") as f:
    f.write(f"{profile}:{autopilot}\t{seed}\t{rc}\t{int(bool(s['landed']))}\t{err}\t{speed}\n")
PY
    cd - > /dev/null
  done
done
echo
status=0
python3 - "$results" <<'PY' || status=$?
import math, sys
rows = {}
for line in open(sys.argv[1]):
    combo, seed, rc, landed, err, speed = line.rstrip("\n").split("\t")
    rows.setdefault(combo, []).append((int(rc), int(landed), float(err), float(speed)))
bad = False
for combo, r in rows.items():
    n = len(r)
    landed = sum(x[1] for x in r)
    ok = sum(1 for x in r if x[0] == 0)
    errs = [x[2] for x in r if x[1] and math.isfinite(x[2])]
    speeds = [x[3] for x in r if x[1] and math.isfinite(x[3])]
    worst = f"{max(errs):.2f} cm" if errs else "-"
    fastest = f"{max(speeds):.3f} m/s" if speeds else "-"
    print(f"{combo:<20} landed {landed}/{n}  exit 0 {ok}/{n}  max error {worst}  "
          f"max speed {fastest}")
    bad |= landed != n or ok != n
sys.exit(1 if bad else 0)
PY
echo "logs in $out"
exit $status
