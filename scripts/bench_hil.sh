#!/usr/bin/env bash
# The HIL landing figure of issue 12: `quadd --hardware PTY --camera URL` against
# `quadd emulate --pty --camera-port 0`, one real-time flight per seed (~30 s each); prints the
# emulator's TRUE touchdown (error from the pad, speed) and quadd's exit code per seed.
# Run after `make build`: scripts/bench_hil.sh [SEEDS...]   (default: 1 2 3 4 5)
set -euo pipefail
cd "$(dirname "$0")/.."
Q="$PWD/target/release/quadd"
out=$(mktemp -d)
for seed in "${@:-1 2 3 4 5}"; do
  for s in $seed; do
    d="$out/$s"; mkdir -p "$d"; cd "$d"
    "$Q" emulate --pty --camera-port 0 --seed "$s" --summary emu.json > emu.out 2>&1 &
    emu=$!
    for _ in $(seq 100); do [ -n "$(sed -n 2p emu.out)" ] && break; sleep 0.1; done
    dev=$(head -1 emu.out); url=$(sed -n 2p emu.out | awk '{print $2}')
    rc=0
    timeout 150 "$Q" --hardware "$dev" --camera "$url" --log hw.mcap --summary hw.json \
      --instance "hilbench$s" > hw.out 2>&1 || rc=$?
    kill -TERM "$emu"; wait "$emu" || true
    python3 - "$s" "$rc" <<'PY'
import json, math, sys
s = json.load(open("emu.json")); t = s["touchdown"] or {}
err = 100 * math.hypot(t.get("x", math.nan), t.get("y", math.nan))
print(f"seed {sys.argv[1]}: quadd exit {sys.argv[2]}, landed {s['landed']}, start "
      f"{[round(v, 2) for v in s['start_offset_m']]} m, touchdown {err:.2f} cm from the pad "
      f"at {t.get('speed', math.nan):.3f} m/s")
PY
    cd - > /dev/null
  done
done
echo "logs in $out"
