#!/usr/bin/env bash
# On the GPU machine: issue 4's timed training run of the defaults at 16,384 worlds, over several 10-minute calls,
# from scratch or resumed from the parts of a kept checkpoint (benchmarks/RESULTS.md, "the H100 30 minutes").
#
#   bash benchmarks/device_timed_run.sh keep                   # keep the files carried under .ckpt/ for a later call
#   bash benchmarks/device_timed_run.sh start MINUTES WAIT_S   # keep, install, start the run, wait up to WAIT_S
#   bash benchmarks/device_timed_run.sh wait WAIT_S            # wait again (exit 3: still running, 0: ended)
#
# A resume's files do not fit one call's 64 MiB with the tree and the package's last part, so they travel in
# several calls: each call copies what it carries under .ckpt/ (run/ckpt_*: a checkpoint's 15 MiB parts, with
# run/history.jsonl and run/log.txt; kcache/kc.tgz: a Warp kernel cache) into KEEP (default $HOME/keep), which lasts
# as long as that machine. `start` resumes when KEEP/run/ckpt_* are there and unpacks KEEP/kcache/kc.tgz first.
# Paths (relative to the repository root, as carried): UNPACK (default .dev/unpack.sh, a copy of the shared device
# unpack script), DATA (default .dev/data, a copy of the shared generator outputs), CARRIED (default .ckpt). Settings: ARM (default base),
# NAME (the sweep's name; only start reads it; a wait reads the ARM its start recorded), WARM (default 1), EVAL_EVERY (default 100), CKPT (1: send the checkpoint's parts back
# each call; default 1), INSTALL (1: install the project with pip first; default 1).
# Each call copies to $OUT: ckpt_* (the latest checkpoint in 15 MiB parts: a returned file may be 16 MiB at most),
# history.jsonl, log.txt, metrics.json; once the run ended also the sweep's JSON and the kernel cache (kc.tgz).
set -uo pipefail
what=${1:-}  # not "mode": the unpack script, sourced below, sets that name
case "$what $#" in
  "keep 1"|"start 3"|"wait 2") ;;
  *) echo "usage: bash benchmarks/device_timed_run.sh keep | start MINUTES WAIT_S | wait WAIT_S" >&2; exit 2;;
esac
UNPACK=${UNPACK:-.dev/unpack.sh} DATA=${DATA:-.dev/data} KEEP=${KEEP:-$HOME/keep} CARRIED=${CARRIED:-.ckpt}
if [ "$what" != wait ] && [ -d "$CARRIED" ]; then
  mkdir -p "$KEEP" && cp -r "$CARRIED/." "$KEEP/" && echo "kept: $(cd "$KEEP" && find . -type f | sort | tr '\n' ' ')"
fi
[ "$what" = keep ] && exit 0
W=$HOME/w O=$HOME/o
# a wait call is not told the ARM its start was given: the start records it, and a wait reads it back
if [ "$what" = wait ] && [ -z "${ARM:-}" ] && [ -f "$W/arm" ]; then ARM=$(cat "$W/arm"); fi
ARM=${ARM:-base} NAME=${NAME:-base_timed}
RUN=$W/runs/$ARM
log=$W/run.log
if [ "$what" = start ]; then  # a wait needs neither the packages nor the project installed: the run has them
  source "$UNPACK" install || exit 1
  if [ "${INSTALL:-1}" = 1 ]; then
    python3 -m pip install -q --no-deps --no-build-isolation -e . > /dev/null 2>&1 || { echo "pip install failed"; exit 1; }
  fi
  if [ -f "$KEEP/kcache/kc.tgz" ]; then mkdir -p ~/.cache && tar -C ~/.cache -xzf "$KEEP/kcache/kc.tgz" && echo "kernel cache unpacked"; fi
  mkdir -p "$W" "$O" "$RUN" && echo "$ARM" > "$W/arm"
  RESUME=0
  if ls "$KEEP"/run/ckpt_* > /dev/null 2>&1; then
    cat "$KEEP"/run/ckpt_* > "$RUN/checkpoint.pt" && cp "$KEEP/run/history.jsonl" "$KEEP/run/log.txt" "$RUN/"
    sha256sum "$RUN/checkpoint.pt"; RESUME=1
  fi
  nvidia-smi --query-gpu=name,driver_version --format=csv,noheader
  bash benchmarks/detached.sh start "$log" env RESUME=$RESUME PROC_COUNT=256 HELD=0 WORLDS=16384 MINUTES="$2" REFINE=0 \
    WARM="${WARM:-1}" EVAL_EVERY="${EVAL_EVERY:-100}" NAME="$NAME" WORK="$W" PYTHONUNBUFFERED=1 \
    bash benchmarks/sweep_and_refine.sh "$DATA" "$O" "$ARM"
  secs=$3
else
  secs=$2
fi
bash benchmarks/detached.sh wait "$log" "$secs" "$RUN/log.txt"; rc=$?
grep -h "eval" "$RUN/log.txt" | tail -n 4 | cut -c1-300
if [ "${CKPT:-1}" = 1 ] && [ -f "$RUN/checkpoint.pt" ]; then
  # checkpoints are written atomically (rename), so a copy is whole; split the copy
  cp "$RUN/checkpoint.pt" "$W/checkpoint_copy.pt" && (cd "$OUT" && split -b 15M -d "$W/checkpoint_copy.pt" ckpt_) && sha256sum "$W/checkpoint_copy.pt"
fi
cp "$RUN/history.jsonl" "$RUN/log.txt" "$OUT/" 2> /dev/null
[ -f "$RUN/metrics.json" ] && cp "$RUN/metrics.json" "$OUT/"
if [ $rc = 0 ]; then
  cp "$O"/train_sweep_*.json "$OUT/" 2> /dev/null  # a glob: a wait call is not told the NAME its start was given
  [ -d ~/.cache/warp ] && tar -C ~/.cache -czf "$OUT/kc.tgz" warp
  ls -la "$OUT"
fi
exit $rc
