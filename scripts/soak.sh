#!/usr/bin/env bash
# Soak test of issue 13 (not in CI; docs/soak.md): for DURATION seconds, in a loop,
#   1. a `quadd --sim` landing (lockstep) that is, at random, left alone, stopped by
#      SIGINT/SIGTERM/SIGHUP, or SIGKILLed at a random moment and started again; every log is
#      checked with `quadd replay` (a killed run's log must replay its readable prefix);
#   2. a `quadd emulate --pty` vehicle fed random bytes (and MAVLink start bytes) on its
#      device, then flown by `quadd --hardware` for a moment and stopped with Ctrl-C twice; the
#      emulator must survive the garbage and write its summary on SIGTERM.
# A crash is an exit by a signal that should not kill quadd (any but SIGKILL and a signal sent
# before quadd's handlers were in, read from /proc/PID/status), an exit code outside the pinned
# 0/1/2, or "panicked" on stderr; an unreadable log is one `quadd replay` refuses (exit 2); a
# missing log is a run that was not killed and left none (any exit code). docs/soak.md.
# Usage (after `make build`): nice -n 19 scripts/soak.sh [DURATION_S=1800] [SEED=1]
# (QUADD=PATH runs another copy of the `quadd` launcher, with its quadd-main beside it.)
set -uo pipefail
cd "$(dirname "$0")/.."
Q="${QUADD:-$PWD/target/release/quadd}"   # QUADD: a copy, so a rebuild during the soak is not seen
DURATION=${1:-1800}
RANDOM=${2:-1}
work=$(mktemp -d)
end=$(( $(date +%s) + DURATION ))
runs=0; crashes=0; unreadable=0; killed=0; stopped=0; completed=0
early=0; early_killed=0; nolog_killed=0; nolog_early=0; missing=0; nosummary=0; ready_ms=()
emu_runs=0; emu_crashes=0; hw_runs=0; hw_crashes=0
note() { echo "soak: $*" >&2; }
crash_check() { # $1 exit code, $2 stderr file, $3 the signal that may kill it (number, or 0)
  local rc=$1 err=$2 sent=$3
  if grep -q "panicked" "$err"; then return 1; fi
  if [ "$rc" -gt 128 ]; then [ "$((rc - 128))" -eq "$sent" ] && return 0; return 1; fi
  [ "$rc" -le 2 ]
}
# Whether process $1 holds or handles SIGHUP, SIGINT and SIGTERM: bits 0, 1 and 14 of its
# SigBlk or SigCgt mask in /proc/PID/status (proc(5)). The `quadd` launcher blocks them with its
# first instructions and execs quadd-main, which installs its handlers first thing in main (the
# dynamic loader maps ~240 shared libraries, mostly OpenCV's, before that: 0.1-2.5 s under
# load) and then unblocks them; a signal in between is held and handled. Before the launcher's
# block (its own ~1 ms start) SIGTERM and SIGHUP kill it, and SIGINT is ignored (bash starts
# background jobs of a script with SIGINT ignored).
handlers_in() {
  local b c
  b=$(awk '/^SigBlk:/ {print $2}' "/proc/$1/status" 2> /dev/null)
  c=$(awk '/^SigCgt:/ {print $2}' "/proc/$1/status" 2> /dev/null)
  [ -n "$b" ] && [ -n "$c" ] && { [ $(( 0x$b & 0x4003 )) -eq $(( 0x4003 )) ] || [ $(( 0x$c & 0x4003 )) -eq $(( 0x4003 )) ]; }
}
now_ms() { echo $(( $(date +%s%N) / 1000000 )); }
i=0
while [ "$(date +%s)" -lt "$end" ]; do
  i=$((i + 1)); d="$work/$i"; mkdir -p "$d"; cd "$d"
  # 1. a landing, perhaps interrupted: nothing, a handled signal (SIGINT/SIGTERM/SIGHUP), or
  #    SIGKILL, 0-3 s after the start; two times in three a handled signal is sent only once
  #    the handlers are in (then it must stop quadd cleanly), else at its time whatever the
  #    state (before the handlers it is an "early" signal, expected to kill).
  choice=$((RANDOM % 3)); sig=0; wait_handlers=0
  case $choice in
    1) sigs=(2 15 1); sig=${sigs[$((RANDOM % 3))]}; [ $((RANDOM % 3)) -ne 0 ] && wait_handlers=1 ;;
    2) sig=9 ;;
  esac
  delay_ms=$(( RANDOM % 3000 ))
  "$Q" --sim --scenario landing --seed "$i" --log run.mcap --summary s.json \
    --instance "soak$$" > out.txt 2> err.txt &
  pid=$!
  t0=$(now_ms); ready=""
  # Watch for the handlers (every 10 ms) until the signal is due, and the run on.
  while kill -0 "$pid" 2> /dev/null; do
    t=$(( $(now_ms) - t0 ))
    if [ -z "$ready" ] && handlers_in "$pid"; then ready=$t; ready_ms+=("$t"); fi
    if [ "$sig" -ne 0 ]; then
      if [ "$wait_handlers" -eq 1 ]; then
        [ -n "$ready" ] && [ "$t" -ge $(( ready + delay_ms )) ] && break
        [ "$t" -gt 30000 ] && break   # never in 30 s: send anyway (counted early below)
      elif [ "$t" -ge "$delay_ms" ]; then
        break
      fi
    elif [ -n "$ready" ]; then
      break
    fi
    sleep 0.01
  done
  is_early=0
  if [ "$sig" -ne 0 ] && [ "$sig" -ne 9 ] && [ -z "$ready" ] && ! handlers_in "$pid"; then
    is_early=1; early=$((early + 1))
  fi
  if [ "$sig" -ne 0 ] && ! kill "-$sig" "$pid" 2> /dev/null; then
    sig=0; is_early=0   # the run had ended by itself before the signal was due
  fi
  wait "$pid" 2> /dev/null; rc=$?
  runs=$((runs + 1))
  # SIGKILL may kill it, and so may an early signal; a handled signal must not.
  may_kill=0; [ "$sig" -eq 9 ] || [ "$is_early" -eq 1 ] && may_kill=$sig
  if ! crash_check "$rc" err.txt "$may_kill"; then
    crashes=$((crashes + 1)); note "run $i: crash (exit $rc, signal sent $sig, early $is_early)"; cp -r "$d" "$work/crash-$i"
  fi
  died=0; [ "$sig" -ne 0 ] && [ "$rc" -eq $((128 + sig)) ] && died=1
  if [ "$died" -eq 1 ] && [ "$sig" -eq 9 ]; then killed=$((killed + 1))
  elif [ "$died" -eq 1 ]; then early_killed=$((early_killed + 1))
  elif [ "$sig" -ne 0 ] && [ "$is_early" -eq 0 ]; then stopped=$((stopped + 1))
  else completed=$((completed + 1)); fi   # no signal, or an early SIGINT that was ignored
  if [ -s run.mcap ]; then
    "$Q" replay run.mcap > replay.txt 2>&1; r=$?
    if [ "$r" -eq 2 ] || [ "$r" -gt 2 ] || ! grep -q "compared" replay.txt; then
      unreadable=$((unreadable + 1)); note "run $i: log unreadable (replay exit $r)"; cp -r "$d" "$work/unreadable-$i"
    fi
  elif [ "$died" -eq 1 ] && [ "$sig" -eq 9 ]; then
    nolog_killed=$((nolog_killed + 1))   # SIGKILLed before the recorder's first chunk
  elif [ "$died" -eq 1 ]; then
    nolog_early=$((nolog_early + 1))     # killed by an early signal, before main
  else
    # quadd ran (or exited by itself) and left no log: a failure, whatever the exit code.
    missing=$((missing + 1)); note "run $i: no log (exit $rc): $(head -c 300 err.txt)"; cp -r "$d" "$work/nolog-$i"
  fi
  # Every run asked for --summary writes one, whatever ends it, unless it was killed
  # (SIGKILL, or a signal before the launcher's block).
  if [ "$died" -eq 0 ] && [ ! -s s.json ]; then
    nosummary=$((nosummary + 1)); note "run $i: no summary (exit $rc, signal $sig): $(head -c 300 err.txt)"; cp -r "$d" "$work/nosummary-$i"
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
      if [ "$hrc" -le 2 ] && [ ! -s hw.json ]; then
        nosummary=$((nosummary + 1)); note "run $i: --hardware wrote no summary (exit $hrc)"; cp -r "$d" "$work/hwnosummary-$i"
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
if [ ${#ready_ms[@]} -gt 0 ]; then
  sorted=$(printf '%s\n' "${ready_ms[@]}" | sort -n)
  n=${#ready_ms[@]}
  handlers="signals held or handled after $(echo "$sorted" | head -1)/$(echo "$sorted" | sed -n "$(( (n + 1) / 2 ))p")/$(echo "$sorted" | tail -1) ms (min/median/max of ${n}, 10 ms polling)"
else
  handlers="handlers never seen"
fi
echo "soak: ${DURATION} s, sim runs ${runs} (completed ${completed}, stopped by a handled signal ${stopped}, SIGKILLed ${killed}, killed by an early signal ${early_killed} of ${early} sent before the handlers), crashes ${crashes}, unreadable logs ${unreadable}, missing logs ${missing}, missing summaries ${nosummary}; no log and expected: SIGKILLed before the first chunk ${nolog_killed}, killed early ${nolog_early}; ${handlers}; emulator runs ${emu_runs} fed garbage, emulator crashes ${emu_crashes}; hardware runs ${hw_runs}, hardware crashes or hangs ${hw_crashes}; kept: ${work}"
[ "$crashes" -eq 0 ] && [ "$unreadable" -eq 0 ] && [ "$missing" -eq 0 ] && [ "$nosummary" -eq 0 ] && [ "$emu_crashes" -eq 0 ] && [ "$hw_crashes" -eq 0 ]
