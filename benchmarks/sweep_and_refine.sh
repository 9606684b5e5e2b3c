#!/usr/bin/env bash
# One GPU session's training check, end to end: a side-by-side training sweep, the best run exported as a
# policy file, and `morph-warp refine` with it on the shared clips and on clean walks (optionally on 200 held-out
# procedural clips).
#
#   bash benchmarks/sweep_and_refine.sh DATA OUT [ARM ...]
#
# DATA is the folder holding the shared generator outputs (mdm_dance/, mdm_text/); OUT receives the sweep's
# table (train_sweep_<NAME>.json), the best policy (best_policy.pt), the best run's history and curves
# (best_history.jsonl, best_curves.png), its final metrics with each clip's evaluation (best_metrics.json: per
# category with benchmarks/refine_by_category.py --other shared) and the refine reports (refine_*.json).
# ARMs name configs of the sweep (default: base kl10 kl30):
#   base   the defaults (since 2026-12-24 kl10s16f25's settings)
#   the from-scratch arms below also pin that day's earlier defaults, --ppo.steps-per-env 32 --env.first-frame-share 0,
#   unless they name them (and body25 the earlier --ppo.desired-kl 0.03), so each is the run benchmarks/RESULTS.md names
#   bf16   the defaults with --ppo.bf16 (the networks in bfloat16 on CUDA: a faster PPO update; its learning per
#          iteration against base's)
#   kl10   --ppo.desired-kl 0.1                 kl30   --ppo.desired-kl 0.3
#   body25 --env.max-body-error-m 0.25
#   kl10w4 --ppo.desired-kl 0.1 --motion-weights 4 4 1 (from scratch, the shared clips drawn 4 times as often as the
#          procedural ones: issue 4's 30 minutes from scratch, e.g. WORLDS=16384 PROC_COUNT=256 over several calls)
#   kl10s16 --ppo.desired-kl 0.1 --ppo.steps-per-env 16 (from scratch: half the rollout, so twice the updates a minute;
#          checkpoints and evaluations every 40 and 50 iterations, the same minutes apart as the other arms' 20 and 25)
#   kl10s16f25 kl10s16 with --env.first-frame-share 0.25 (a quarter of the episodes start at frame 0, where the
#          evaluation and refine start and where the runs are left behind)
#   kl10ff --ppo.desired-kl 0.1 --env.velocity-feedforward
#   kl10kv3 --ppo.desired-kl 0.1 --env.k-vel 3
#   kl10slip --ppo.desired-kl 0.1 --env.w-slip 0.2 (the contact-slip term)
#   kl10f25 --ppo.desired-kl 0.1 --env.first-frame-share 0.25 (a quarter of the episodes start at frame 0)
#   kl10sg --ppo.desired-kl 0.1 --env.w-slip 0.5 --env.slip-gate reference (slip where the reference stands)
#   init   --init INIT --init-critic-iterations 20 (continue the bundled policy or INIT, trained by this script's kl10
#          arm, then its init, initw4, stiff3, stiff and stiff4mm arms: its actor, normaliser, settings (now stiff4mm's
#          contact and plane) and last learning rate; a new critic learns alone first)
#   initw4 init with --motion-weights 4 4 1 (the shared dance and text clips drawn 4 times as often as the
#          procedural ones: with PROC_COUNT=256 they had 16-18% of the draws, 39% with this at the run's end)
#   stiff  initw4 with --env.contact-timeconst-s 0.0083 --env.substeps 4 (a stiffer floor contact at 240 Hz, for
#          issue 6's Penetrate; twice the default's solver steps per env step, 4/3 of stiff3's; the bundled policy's
#          contact since 2026-12-25)
#   stiff3 initw4 with --env.contact-timeconst-s 0.0125 --env.substeps 3 (a contact between the default and stiff's, at
#          180 Hz: 1.5 times the solver steps; trained 18 minutes, then 21 more, it was the bundled policy until
#          2026-12-24, now benchmarks/policies/stiff3c_604.pt; continuing that with this arm keeps its contact)
#   stiff4mm stiff with --env.floor-height-m 0.004 (the simulated plane 4 mm over the motions' floor instead of 2.5: with
#          INIT=benchmarks/policies/stiff_418.pt only refined on it, it reached Penetrate 0.59 mm on the shared clips and
#          0.27 held-out but the walks' MPJPE rose to 40.6 mm, benchmarks/RESULTS.md "The floor plane raised"; this
#          arm trains on that plane: 18 minutes from stiff_418 gave the bundled policy of 2026-12-25, whose own config
#          has this contact and plane, so `init` continues it on them; stiff_418.pt is in git commit 43901b6)
#   plane5 init with --motion-weights 4 4 1 --env.floor-height-m 0.005 (the bundled policy continued on its contact with
#          the plane 1 mm higher: refined on it untrained, the shared clips' Penetrate fell 0.65 -> 0.51 mm but one shared
#          clip and one walk were lost, benchmarks/RESULTS.md "refined on a plane 1 mm higher"; trained on it, as the 4 mm
#          plane only worked that way)
#   shared16 init with --motion-weights 16 16 1 (the shared dance and text clips weighted 4 times initw4's 4 against
#          each procedural clip's 1, before the hard-negative weights: for the shared clips' IFR and MPJPE, which
#          initw4's weights moved 7 -> 8 of 14; the bundled policy's contact and plane)
#   f25    init with --motion-weights 4 4 1 --env.first-frame-share 0.25 (a quarter of the episodes start at frame 0,
#          as refine does, which the from-scratch defaults have had since 2026-12-24 and the bundled policy's own
#          config has not (0): the clean walks over 40 mm lose it in their gait start, benchmarks/RESULTS.md "The
#          clean walks' error in time")
#   look   init with --motion-weights 4 4 1 --env.lookahead-steps 5 15 (the observation also shows the reference's body
#          positions 1/6 and 1/2 s ahead, kernels/lookahead.py; the bundled policy's first layer is widened with zero
#          weights for them, so the run starts from its actions: for the abrupt starts that the clean walks lose their
#          error in and the failing shared clips fall in, benchmarks/RESULTS.md "fall in their first 0.4-1.3 s")
#   stiff3s16f25 stiff3 with --ppo.steps-per-env 16 --env.first-frame-share 0.25 (the from-scratch settings of
#          2026-12-24, which the bundled policy's own config does not have: continuing it on them, and on stiff3's
#          contact; the plane stays the init policy's)
#   slip   initw4 with --env.w-slip 0.5 (the contact-slip term, kernels/contact_slip.py, on the feet that touch the
#          floor: for issue 6's Skate, the policy's feet slide while the reference's stand; tried before only on one
#          walk on CPU; continuing the bundled policy keeps its contact and plane)
#   initrr init with --env.max-root-drift-m 1.0 (training episodes judge the pose about the root and end only when
#          the pelvis trails the reference by 1 m: for the dance clips that glide; refine keeps the paper's rule)
# Settings, from the environment: MINUTES (training minutes of every run, default 5), WORLDS (per run, default
# 2048), DEVICE (default cuda), HELD (1: also refine 200 held-out procedural clips; default 0), NAME (sweep
# name, default gpu_sweep), PROC_COUNT (procedural training clips, default 32), BASELINE (1: also refine every set with
# the bundled policy, OUT/refine_<set>_bundled.json, for a side-by-side on the same card; default 0), WORK (scratch folder for clips
# and runs, default a new temporary folder), RESUME (1:
# continue the named arms' runs in WORK for MINUTES more, e.g. only the best one of a first call, at the whole device's
# rate; the clips already in WORK are kept), REFINE (0: skip the refines after training, e.g. in the middle calls of a
# long run whose policy is refined only at the end; the exported policy and curves are still written; default 1), INIT
# (the policy the init arms start from: default, the bundled one, or a policy file such as a kept candidate,
# benchmarks/policies/stiff3c_604.pt).
# WARM (1: before training, compile the kernels in a 2-iteration run of the defaults on the shared clips at WORLDS
# worlds, so a timed run's first iteration finds them in Warp's kernel cache: 57 s against 3 s at 16,384 worlds on an
# H100, benchmarks/RESULTS.md; default 0),
# EVAL_EVERY (the evaluation period of every arm in iterations, instead of 25 rollouts of 32 steps: an evaluation of
# all clips from frame 0 feeds only the curve and metrics.json, not the training, and takes about 4 s of a timed run's
# minutes at 16,384 worlds on an H100, so a run against the clock may evaluate less often, e.g. EVAL_EVERY=100).
# DRY=1 prints each arm's NAME=FLAGS as train_sweep.py gets them (the arm's flags and its checkpoint and evaluation
# cadence) and exits without generating or training anything.
# The training set is the shared clips plus PROC_COUNT procedural clips (`morph-warp generate --count PROC_COUNT
# --artifacts random --clean-share 0.5 --seed 1`; 32 as in the H100 sweeps of benchmarks/RESULTS.md).
set -euo pipefail
[ $# -ge 2 ] || { echo "usage: bash benchmarks/sweep_and_refine.sh DATA OUT [ARM ...]" >&2; exit 2; }
DATA=$1 OUT=$2; shift 2
ARMS=("$@"); [ ${#ARMS[@]} -gt 0 ] || ARMS=(base kl10 kl30)
MINUTES=${MINUTES:-5} WORLDS=${WORLDS:-2048} DEVICE=${DEVICE:-cuda} HELD=${HELD:-0} NAME=${NAME:-gpu_sweep}
RESUME=${RESUME:-0} PROC_COUNT=${PROC_COUNT:-32} BASELINE=${BASELINE:-0} REFINE=${REFINE:-1} INIT=${INIT:-default} WARM=${WARM:-0}
[ -d "$DATA/mdm_dance" ] && [ -d "$DATA/mdm_text" ] || { echo "error: $DATA has no mdm_dance/ and mdm_text/" >&2; exit 2; }
[ "$INIT" = default ] || [ -f "$INIT" ] || { echo "error: INIT=$INIT: no such policy file" >&2; exit 2; }
printf -v INIT '%q' "$INIT"  # the arms' flags are split like a shell line (train_sweep.py: shlex)
# The from-scratch arms before 2026-12-24 ran the defaults of then, 32-step rollouts and no first-frame starts; they
# pin those, so each arm stays the run benchmarks/RESULTS.md names. `base` is today's defaults (kl10s16f25's settings).
OLD="--ppo.steps-per-env 32 --env.first-frame-share 0"
declare -A FLAGS=([base]="" [bf16]="--ppo.bf16" [kl10]="--ppo.desired-kl 0.1 $OLD" [kl30]="--ppo.desired-kl 0.3 $OLD"
                [body25]="--ppo.desired-kl 0.03 --env.max-body-error-m 0.25 $OLD"
                [kl10w4]="--ppo.desired-kl 0.1 --motion-weights 4 4 1 $OLD"
                [kl10s16]="--ppo.desired-kl 0.1 --ppo.steps-per-env 16 --env.first-frame-share 0"
                [kl10s16f25]="--ppo.desired-kl 0.1 --ppo.steps-per-env 16 --env.first-frame-share 0.25"
                [kl10ff]="--ppo.desired-kl 0.1 --env.velocity-feedforward $OLD"
                [kl10kv3]="--ppo.desired-kl 0.1 --env.k-vel 3 $OLD"
                [kl10slip]="--ppo.desired-kl 0.1 --env.w-slip 0.2 $OLD"
                [kl10f25]="--ppo.desired-kl 0.1 --ppo.steps-per-env 32 --env.first-frame-share 0.25"
                [kl10sg]="--ppo.desired-kl 0.1 --env.w-slip 0.5 --env.slip-gate reference $OLD"
                [init]="--init $INIT --init-critic-iterations 20"
                [initw4]="--init $INIT --init-critic-iterations 20 --motion-weights 4 4 1"
                [stiff]="--init $INIT --init-critic-iterations 20 --motion-weights 4 4 1 --env.contact-timeconst-s 0.0083 --env.substeps 4"
                [stiff4mm]="--init $INIT --init-critic-iterations 20 --motion-weights 4 4 1 --env.contact-timeconst-s 0.0083 --env.substeps 4 --env.floor-height-m 0.004"
                [plane5]="--init $INIT --init-critic-iterations 20 --motion-weights 4 4 1 --env.floor-height-m 0.005"
                [shared16]="--init $INIT --init-critic-iterations 20 --motion-weights 16 16 1"
                [f25]="--init $INIT --init-critic-iterations 20 --motion-weights 4 4 1 --env.first-frame-share 0.25"
                [look]="--init $INIT --init-critic-iterations 20 --motion-weights 4 4 1 --env.lookahead-steps 5 15"
                [stiff3]="--init $INIT --init-critic-iterations 20 --motion-weights 4 4 1 --env.contact-timeconst-s 0.0125 --env.substeps 3"
                [stiff3s16f25]="--init $INIT --init-critic-iterations 20 --motion-weights 4 4 1 --env.contact-timeconst-s 0.0125 --env.substeps 3 --ppo.steps-per-env 16 --env.first-frame-share 0.25"
                [slip]="--init $INIT --init-critic-iterations 20 --motion-weights 4 4 1 --env.w-slip 0.5"
                [initrr]="--init $INIT --init-critic-iterations 20 --env.max-root-drift-m 1.0")
CONFIGS=()
for arm in "${ARMS[@]}"; do
  [ -n "${FLAGS[$arm]+set}" ] || { echo "error: unknown arm '$arm' (known: ${!FLAGS[*]})" >&2; exit 2; }
  # checkpoints and evaluations every 20 and 25 iterations of a 32-step rollout: an arm with shorter rollouts gets
  # proportionally more iterations between them, so they stay the same minutes apart. The rollout is the flag's, else
  # the default's 16, or for the init arms their policy's (the bundled and the kept ones: 32)
  steps=16; [[ ${FLAGS[$arm]} == *--init* ]] && steps=32
  [[ ${FLAGS[$arm]} =~ --ppo\.steps-per-env\ ([0-9]+) ]] && steps=${BASH_REMATCH[1]}
  CONFIGS+=(--config "$arm=${FLAGS[$arm]} --checkpoint-every $(( 20 * 32 / steps )) --eval-every ${EVAL_EVERY:-$(( 25 * 32 / steps ))}")
done
[ "${DRY:-0}" = 1 ] && WORK=${WORK:-WORK} || WORK=${WORK:-$(mktemp -d)}  # a dry run creates nothing
# 2 iterations and 2 evaluations of the shared clips compile every kernel training and its evaluations launch
WARMUP=(morph-warp train --motions "$DATA/mdm_dance" "$DATA/mdm_text" --out "$WORK/warmup" --device "$DEVICE"
        --worlds "$WORLDS" --iterations 2 --eval-every 1 --seed 0 --vae.epochs 1 --vae.min-steps 10)
if [ "${DRY:-0}" = 1 ]; then
  printf '%s\n' "${CONFIGS[@]}" | grep -vx -- --config
  [ "$WARM" = 1 ] && echo "warm-up: ${WARMUP[*]}"
  exit 0
fi
mkdir -p "$OUT" "$WORK"
HERE=$(cd "$(dirname "$0")" && pwd)
T0=$(date +%s)
stage() { echo "[$(( $(date +%s) - T0 )) s] $*"; }

generate() {  # generate SET FLAGS...: the clips of SET in WORK/SET, unless a resumed sweep has them
  local set=$1; shift
  [ "$RESUME" = 1 ] && [ -d "$WORK/$set/clips" ] && return 0
  morph-warp generate --out "$WORK/$set" "$@" --workers 4 > /dev/null
}
generate proc --count "$PROC_COUNT" --artifacts random --clean-share 0.5 --seed 1 &
generate walks --count 8 --labels walk --artifacts none --seed 7 &
if [ "$HELD" = 1 ]; then generate held --count 200 --artifacts random --clean-share 0.5 --seed 2 & fi
wait
stage "clips generated in $WORK"
if [ "$WARM" = 1 ]; then
  "${WARMUP[@]}" > "$WORK/warmup.log" 2>&1 || { echo "error: the warm-up failed, see $WORK/warmup.log" >&2; exit 1; }
  stage "kernel cache warmed (2 iterations in $WORK/warmup)"
fi

# the sweep exits non-zero when a run failed; the comparison of the others is still worth keeping
python3 "$HERE/train_sweep.py" --out "$WORK/runs" --minutes "$MINUTES" --worlds "$WORLDS" --device "$DEVICE" \
  --motions "$DATA/mdm_dance" "$DATA/mdm_text" "$WORK/proc/clips" --compare end --name "$NAME" "${CONFIGS[@]}" \
  $([ "$RESUME" = 1 ] && echo --resume) || true
cp "$HERE/results/$NAME.json" "$OUT/train_sweep_$NAME.json"
BEST=$(head -n1 "$WORK/runs/best.txt" | awk '{print $1}')
stage "swept; best run: $BEST"
python3 "$HERE/../scripts/export_policy.py" "$WORK/runs/$BEST/checkpoint.pt" "$OUT/best_policy.pt" \
  --rename "$WORK/=RUNS/" --rename "$DATA/=data/"
cp "$WORK/runs/$BEST/history.jsonl" "$OUT/best_history.jsonl"
cp "$WORK/runs/$BEST/metrics.json" "$OUT/best_metrics.json"  # with every clip's final evaluation
[ -f "$WORK/runs/$BEST/curves.png" ] && cp "$WORK/runs/$BEST/curves.png" "$OUT/best_curves.png"

refine_with() {  # refine_with POLICY NAME INPUT...: OUT/refine_NAME.json (POLICY "bundled": the bundled policy)
  local policy=$1 name=$2; shift 2
  morph-warp refine "$@" "$WORK/refined_$name.npz" $([ "$policy" = bundled ] || echo --checkpoint "$policy") \
    --device "$DEVICE" --batch 256 --json "$OUT/refine_$name.json" | tail -n 6
  stage "refined $name"
}
refine() {  # refine SET_NAME INPUT...: with the best run's policy, and with BASELINE=1 the bundled one
  local set=$1; shift
  refine_with "$OUT/best_policy.pt" "$set" "$@"
  if [ "$BASELINE" = 1 ]; then refine_with bundled "${set}_bundled" "$@"; fi
}
[ "$REFINE" = 1 ] || { stage "refines skipped (REFINE=$REFINE)"; exit 0; }
refine shared "$DATA/mdm_dance" "$DATA/mdm_text"
refine walks "$WORK/walks/clips"
if [ "$HELD" = 1 ]; then refine held "$WORK/held/clips"; fi
