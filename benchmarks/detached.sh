#!/usr/bin/env bash
# A long command on a machine whose calls are limited in time (the GPU machine's 10 minutes a call): start it in a
# process session of its own, which outlives the call that started it, then wait for it in later calls.
#
#   bash benchmarks/detached.sh start LOG CMD [ARG ...]   # start CMD, its output to LOG, its pid to LOG.pid
#   bash benchmarks/detached.sh wait LOG SECONDS [FILE ...] # wait up to SECONDS for it to end, then print the last
#                                                          # lines of LOG and of each FILE (e.g. a run's log.txt)
#
# `wait` exits 0 once the command has ended (its exit status is the last line of LOG: "exit N"), 3 while it still
# runs, 1 when it is gone without that line (killed with its wrapper). One training run over several calls this way
# has no per-call restart (no compile, no resume dip): e.g.
#   bash benchmarks/detached.sh start W.log env MINUTES=21 WORK=W bash benchmarks/sweep_and_refine.sh data OUT stiff3
#   bash benchmarks/detached.sh wait W.log 570 W/runs/stiff3/log.txt     # again until it exits 0
set -uo pipefail
usage() { echo "usage: bash benchmarks/detached.sh start LOG CMD [ARG ...] | wait LOG SECONDS [FILE ...]" >&2; exit 2; }
[ $# -ge 3 ] || usage
mode=$1 log=$2; shift 2
# ended: the log's last line is the wrapper's "exit N" (a pid alone could be a zombie or reused)
ended() { [ -f "$log" ] && tail -n 1 "$log" | grep -qE '^exit [0-9]+$'; }
alive() { [ -f "$log.pid" ] && kill -0 "$(cat "$log.pid")" 2> /dev/null; }
running() { ! ended && alive; }
case $mode in
  start)
    running && { echo "error: $log: a command is still running (pid $(cat "$log.pid"))" >&2; exit 2; }
    setsid nohup bash -c '"$@"; echo "exit $?"' detached "$@" > "$log" 2>&1 < /dev/null &
    echo $! > "$log.pid"
    echo "started pid $! (log $log)";;
  wait)
    [[ $1 =~ ^[0-9]+$ ]] || usage
    [ -f "$log.pid" ] || { echo "error: $log.pid: nothing was started with this log" >&2; exit 2; }
    end=$(( $(date +%s) + $1 )); shift
    while running && [ "$(date +%s)" -lt "$end" ]; do sleep 5; done
    for f in "$log" "$@"; do echo "--- $f"; tail -n 6 "$f" 2> /dev/null | tr '\r' '\n' | tail -n 6 | cut -c1-400; done
    if ended; then echo "ended"; exit 0; fi
    if alive; then echo "still running"; exit 3; fi
    echo "error: the command is gone without its exit line (killed?)" >&2; exit 1;;
  *) usage;;
esac
