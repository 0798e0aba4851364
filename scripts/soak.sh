#!/usr/bin/env bash
# Soak test of issue 13 (not in CI; docs/soak.md): for DURATION seconds, in a loop,
#   1. a `quadd --sim` landing (lockstep) that is, at random, left alone, stopped by
#      SIGINT/SIGTERM/SIGHUP, or SIGKILLed at a random moment and started again; every log is
#      checked with `quadd replay` (a killed run's log must replay its readable prefix);
#   2. a `quadd emulate --pty` vehicle fed random bytes (and MAVLink start bytes) on its
#      device, then flown by `quadd --hardware` for a moment and stopped with Ctrl-C twice; the
#      emulator must survive the garbage and write its summary on SIGTERM.
# A crash is an exit by a signal we did not send, an exit code outside the pinned 0/1/2, or
# "panicked" on stderr; an unreadable log is one `quadd replay` refuses (exit 2) or that holds
# no message although the run got past its start.
# Usage (after `make build`): nice -n 19 scripts/soak.sh [DURATION_S=1800] [SEED=1]
set -uo pipefail
cd "$(dirname "$0")/.."
Q="$PWD/target/release/quadd"
DURATION=${1:-1800}
RANDOM=${2:-1}
work=$(mktemp -d)
end=$(( $(date +%s) + DURATION ))
runs=0; crashes=0; unreadable=0; killed=0; stopped=0; completed=0; nolog=0
emu_runs=0; emu_crashes=0; hw_runs=0; hw_crashes=0
note() { echo "soak: $*" >&2; }
crash_check() { # $1 exit code, $2 stderr file, $3 the signal we sent (number, or 0)
  local rc=$1 err=$2 sent=$3
  if grep -q "panicked" "$err"; then return 1; fi
  if [ "$rc" -gt 128 ]; then [ "$((rc - 128))" -eq "$sent" ] && return 0; return 1; fi
  [ "$rc" -le 2 ]
}
i=0
while [ "$(date +%s)" -lt "$end" ]; do
  i=$((i + 1)); d="$work/$i"; mkdir -p "$d"; cd "$d"
  # 1. a landing, perhaps interrupted
  choice=$((RANDOM % 3)); sig=0
  case $choice in
    1) sigs=(2 15 1); sig=${sigs[$((RANDOM % 3))]} ;;
    2) sig=9 ;;
  esac
  "$Q" --sim --scenario landing --seed "$i" --log run.mcap --summary s.json \
    --instance "soak$$" > out.txt 2> err.txt &
  pid=$!
  if [ "$sig" -ne 0 ]; then
    sleep "$((RANDOM % 3)).$((RANDOM % 10))"
    kill "-$sig" "$pid" 2> /dev/null
  fi
  wait "$pid" 2> /dev/null; rc=$?
  runs=$((runs + 1))
  sent=$sig; [ "$sig" -ne 9 ] && sent=0   # a handled signal must not kill quadd
  if ! crash_check "$rc" err.txt "$sent"; then
    crashes=$((crashes + 1)); note "run $i: crash (exit $rc, signal sent $sig)"; cp -r "$d" "$work/crash-$i"
  fi
  if [ "$sig" -eq 9 ] && [ "$rc" -eq 137 ]; then killed=$((killed + 1));
  elif [ "$sig" -ne 0 ]; then stopped=$((stopped + 1)); else completed=$((completed + 1)); fi
  if [ -s run.mcap ]; then
    "$Q" replay run.mcap > replay.txt 2>&1; r=$?
    if [ "$r" -eq 2 ] || [ "$r" -gt 2 ] || ! grep -q "compared" replay.txt; then
      unreadable=$((unreadable + 1)); note "run $i: log unreadable (replay exit $r)"; cp -r "$d" "$work/unreadable-$i"
    fi
  else
    nolog=$((nolog + 1))   # killed before the recorder had written anything
  fi
  # 2. every third iteration: the emulator fed garbage, then a short hardware flight
  if [ $((i % 3)) -eq 0 ]; then
    "$Q" emulate --pty --seed "$i" --summary emu.json > emu.out 2> emu.err &
    emu=$!
    for _ in $(seq 100); do [ -s emu.out ] && break; sleep 0.1; done
    dev=$(head -1 emu.out)
    emu_runs=$((emu_runs + 1))
    if [ -n "$dev" ]; then
      { head -c $((4096 + RANDOM)) /dev/urandom; printf '\xfd\x09\x00\x00\x00\x01\x01'; \
        head -c $((RANDOM % 512)) /dev/urandom; } > "$dev" 2> /dev/null
      "$Q" --hardware "$dev" --scenario hover --log hw.mcap --summary hw.json \
        --instance "soakhw$$" --quiet > hw.out 2> hw.err &
      hw=$!
      sleep "$((2 + RANDOM % 4))"
      kill -INT "$hw" 2> /dev/null; sleep 0.5; kill -INT "$hw" 2> /dev/null
      # The pre-arm waits end by themselves (10 s heartbeat, 5 s checks); never hang.
      for _ in $(seq 300); do kill -0 "$hw" 2> /dev/null || break; sleep 0.1; done
      if kill -0 "$hw" 2> /dev/null; then
        hw_crashes=$((hw_crashes + 1)); note "run $i: --hardware hung after two SIGINT"; kill -9 "$hw"
      fi
      wait "$hw" 2> /dev/null; hrc=$?
      hw_runs=$((hw_runs + 1))
      if ! crash_check "$hrc" hw.err 0; then
        hw_crashes=$((hw_crashes + 1)); note "run $i: --hardware crash (exit $hrc)"; cp -r "$d" "$work/hwcrash-$i"
      fi
    fi
    if ! kill -0 "$emu" 2> /dev/null; then
      emu_crashes=$((emu_crashes + 1)); note "run $i: the emulator died on garbage"
    fi
    kill -TERM "$emu" 2> /dev/null; wait "$emu" 2> /dev/null; erc=$?
    if ! crash_check "$erc" emu.err 0 || [ ! -s emu.json ]; then
      emu_crashes=$((emu_crashes + 1)); note "run $i: emulator exit $erc, summary $(test -s emu.json && echo written || echo missing)"
      cp -r "$d" "$work/emucrash-$i"
    fi
  fi
  cd "$work"; rm -rf "$d"
done
echo "soak: ${DURATION} s, sim runs ${runs} (completed ${completed}, stopped by a signal ${stopped}, SIGKILLed ${killed}), crashes ${crashes}, unreadable logs ${unreadable}, runs killed before any log ${nolog}; emulator runs ${emu_runs} fed garbage, emulator crashes ${emu_crashes}; hardware runs ${hw_runs}, hardware crashes or hangs ${hw_crashes}; kept: ${work}"
[ "$crashes" -eq 0 ] && [ "$unreadable" -eq 0 ] && [ "$emu_crashes" -eq 0 ] && [ "$hw_crashes" -eq 0 ]
