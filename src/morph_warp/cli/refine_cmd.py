"""``morph-warp refine IN... OUT``: physics refinement of motion files with imitation selection."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

HELP = "make motions physically plausible: simulate each clip with the trained policy, keep it when it imitates well"

DESCRIPTION = HELP + """.

Reads every clip of IN (files or directories, any supported format; an MDM results.npy holds many),
preprocesses it (tilt correction, first frame onto the floor), retargets it onto the simulated
humanoid and simulates all clips in parallel worlds from their first frame with the policy's mean
action, with the simulation settings the policy was trained with (its saved env config: rates, floor
contact, gains, floor height; the bundled policy's contact is 0.0083 s at 240 Hz solver steps, its plane 4 mm
over the motions' floor). Imitation
selection: a clip whose refined motion stays within --tau (MPJPE, metres) of the input keeps the
refined motion, else the input (IFR = share kept as input). A rejected clip is refined again up to
--retries times, each time turned about the vertical and shifted along the floor (the same task for the
physics with other rounding: which borderline clips pass is partly rounding); the first accepted try is
kept, moved back into the input's place, and its source records the move (--retry-mode parallel simulates the
tries beside the first pass instead of after it). OUT (.npz) holds, per
clip, the input, the refined joints, body transforms, local rotations, root translation, the MPJPE, the verdict and
the metrics before and after (schema: morph_warp.motion.formats.refined); it is written last and
atomically. Prints a before/after metrics table.

Sharding (a large dataset over several processes): --shard I/N (or, without it, torchrun's RANK /
WORLD_SIZE) refines only shard I: the global clip list (every clip of IN, in order) is cut into
blocks of --batch clips and block b goes to shard b mod N. Shard I writes OUT.shard-I-of-N.npz (and
--json/--rerun/--usd files renamed the same way, --bvh/--humanml3d into DIR/shard-I-of-N); a
crashed shard is rerun alone. Then morph-warp refine-merge OUT.shard-*-of-N.npz OUT.npz writes the
same file an unsharded run with the same --batch would (module morph_warp.pipeline.shards), up to the
--retries tries: a try moves a clip as the unsharded run does but simulates it in the shard's own batch (with
--retry-mode parallel the first placements too), so a borderline clip can be decided otherwise (rounding).

Long clips: a clip longer than --chunk-seconds is simulated in chunks of that length overlapping by
--chunk-overlap-seconds, each in a world of its own (in parallel) from the reference state at its
first frame, and stitched back (in each overlap a linear blend from the earlier chunk to the later:
positions linearly, rotations by slerp). Selection and metrics stay per input clip. The simulation
then holds at most --batch x chunk frames at once, so a 30-minute clip refines in bounded memory.
Clips no longer than a chunk are simulated as before (module morph_warp.pipeline.chunks).

Out of memory: when building the simulation or simulating a batch runs out of (GPU or host) memory,
the number of parallel worlds is halved and the simulation starts over, down to 1 world, with a
one-line warning; the output is the one --batch of that number gives, and records it as "worlds"."""

COLUMNS = (("penetrate_mm", "Penetrate mm"), ("float_mm", "Float mm"), ("skate_mm", "Skate mm"), ("pfc", "PFC"))
PER_CLIP_ROWS = 20
# progress bar label of each stage of pipeline.refine.refine_motions
STAGES = {"prepare": "preparing", "simulate": "simulating", "select": "selecting"}


def add_parser(sub) -> None:
    from morph_warp.cli.common import add_input_arguments
    from morph_warp.pipeline.refine import BATCH_DEFAULT_TEXT
    from morph_warp.pipeline.retry import DEFAULT_RETRIES, DEFAULT_RETRY_MODE, RETRY_MODES

    p = sub.add_parser("refine", help=HELP, description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("inputs", nargs="+", metavar="IN", help="motion files or directories (any supported format)")
    p.add_argument("out", metavar="OUT", help="the refined motions, a .npz (written atomically, last)")
    p.add_argument("--checkpoint", metavar="FILE.pt", default=None,
                   help="policy checkpoint (a checkpoint.pt of morph-warp train); default: the bundled assets/default_policy.pt")
    p.add_argument("--device", default="cpu", help="simulation and policy device: cpu, cuda, cuda:N (default: cpu)")
    p.add_argument("--batch", type=int, default=None,
                   help=f"clips simulated in parallel worlds (default: {BATCH_DEFAULT_TEXT}; at most the clip count). On CPU "
                        "the same inputs, --batch and --seed give the same output bit for bit. On a GPU they do not: "
                        "the physics kernels sum in no fixed order (MuJoCo Warp), so a clip's result changes a "
                        "little from run to run and with the other clips of its batch, and a borderline clip can "
                        "pass one run and fail the next")
    p.add_argument("--tau", type=float, default=0.5,
                   help="imitation selection: keep the refined motion when its MPJPE to the input is below this, "
                        "metres (default: 0.5)")
    p.add_argument("--retries", type=int, default=DEFAULT_RETRIES, metavar="N",
                   help="refine each clip that selection rejected up to N more times, each time turned about the "
                        "vertical and shifted along the floor (the same task for the physics, other rounding), and "
                        "keep the first try accepted, moved back into place; 0: one pass only "
                        f"(default: {DEFAULT_RETRIES})")
    p.add_argument("--retry-mode", choices=RETRY_MODES, default=DEFAULT_RETRY_MODE,
                   help="how the --retries tries run: 'sequential' refines the rejected clips again after the first "
                        "pass; 'parallel' simulates every clip's tries beside it in the same batches (1 + N worlds a "
                        "clip, the same moves; the first accepted in try order is kept), "
                        "faster where many clips are rejected and every placement fits one --batch, slower where "
                        f"few are (default: {DEFAULT_RETRY_MODE})")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of torch, the simulator's random stream and the retries' moves (default: 0)")
    p.add_argument("--json", metavar="REPORT", default=None, help="also write per-clip verdicts, metrics and timings as JSON")
    p.add_argument("--rerun", metavar="FILE.rrd", default=None,
                   help="record input and refined skeletons side by side, foot contacts, rewards and MPJPE per clip "
                        "(rerun viewer)")
    p.add_argument("--usd", metavar="FILE.usda", default=None,
                   help="also write the selected motions as UsdSkel animations (.usda, .usdc, .usd)")
    p.add_argument("--bvh", metavar="DIR", default=None, help="also write one BVH file per selected motion into DIR")
    p.add_argument("--humanml3d", metavar="DIR", default=None,
                   help="also write the selected motions in HumanML3D layout (DIR/new_joints/NAME.npy at 20 fps, "
                        "DIR/texts/NAME.txt with the condition, empty without one, DIR/all.txt), ready for fine-tuning a generator")
    p.add_argument("--keep-convention", action="store_true",
                   help="write OUT and the USD stage Y-up when the inputs are Y-up files (HumanML3D, MDM, BVH); default Z-up")
    p.add_argument("--chunk-seconds", type=float, default=20.0, metavar="S",
                   help="simulate clips longer than S seconds in overlapping chunks of S seconds, in parallel worlds, "
                        "and stitch them (bounded memory for long clips); 0: never (default: 20)")
    p.add_argument("--chunk-overlap-seconds", type=float, default=2.0, metavar="S",
                   help="overlap of consecutive chunks, seconds, blended from the earlier chunk to the later one; "
                        "at most half of --chunk-seconds (default: 2)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="processes for the per-clip host work (preprocessing, metrics, selection) and, with "
                        "--device cpu, for simulating the batches of --batch clips in parallel (the output of one "
                        "process with the same --batch; each worker holds a batch of worlds in memory; e.g. "
                        "--batch 64 --workers 4 for 256 clips on 4 cores); "
                        "default: with --device cpu, two batches or more and 300 s of motion or more, one per batch "
                        "up to min(CPUs, 8); "
                        "else 1 below 256 clips, else min(CPUs, 8)")
    p.add_argument("--shard", metavar="I/N", default=None,
                   help="refine only shard I of N (blocks of --batch clips, block b to shard b mod N) into "
                        "OUT.shard-I-of-N.npz; default under torchrun: RANK/WORLD_SIZE; merge with refine-merge")
    add_input_arguments(p)
    p.set_defaults(func=run)


def _check_arguments(args) -> None:
    from morph_warp.cli.common import check_writable
    from morph_warp.errors import InputError
    from morph_warp.pipeline.retry import check_retries

    if Path(args.out).suffix.lower() != ".npz":
        raise InputError(args.out, "OUT must be a .npz file")
    if not (math.isfinite(args.tau) and args.tau >= 0):
        raise InputError("--tau", f"must be a number >= 0, got {args.tau}")
    if args.batch < 1:
        raise InputError("--batch", f"must be >= 1, got {args.batch}")
    if args.seed < 0:
        raise InputError("--seed", f"must be >= 0, got {args.seed}")
    check_retries(args.retries)  # --retry-mode: argparse's choices
    if not (math.isfinite(args.chunk_seconds) and args.chunk_seconds >= 0):
        raise InputError("--chunk-seconds", f"must be a number >= 0 (0: no chunking), got {args.chunk_seconds}")
    if not (math.isfinite(args.chunk_overlap_seconds) and args.chunk_overlap_seconds >= 0):
        raise InputError("--chunk-overlap-seconds", f"must be a number >= 0, got {args.chunk_overlap_seconds}")
    if args.rerun is not None and Path(args.rerun).suffix.lower() != ".rrd":
        raise InputError(args.rerun, "the --rerun recording must be a .rrd file")
    if args.usd is not None and Path(args.usd).suffix.lower() not in (".usda", ".usdc", ".usd"):
        raise InputError(args.usd, "the --usd file must end in .usda, .usdc or .usd")
    check_writable(args.out, "OUT")  # also: OUT is no directory, --bvh and --humanml3d are no files
    for flag, value, directory in (("--json", args.json, False), ("--rerun", args.rerun, False), ("--usd", args.usd, False),
                                   ("--bvh", args.bvh, True), ("--humanml3d", args.humanml3d, True)):
        if value is not None:
            check_writable(value, flag, directory)


def _checkpoint(args) -> Path:
    from morph_warp.errors import InputError
    from morph_warp.pipeline import policy

    if args.checkpoint is not None:
        return Path(args.checkpoint)
    bundled = policy.bundled_checkpoint()
    if bundled is None:
        raise InputError("--checkpoint", f"no bundled checkpoint is installed (assets/{policy.DEFAULT_CHECKPOINT}); "
                                         "pass --checkpoint PATH to a checkpoint.pt written by morph-warp train")
    return bundled


def _num(v, digits: int = 2) -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{digits}f}"


def _verdict(clip) -> str:
    return "yes" if clip.accepted else ("failed" if clip.failed else "no")


def format_report(result) -> str:
    """The end-of-run text: per-clip rows (up to 20 clips), the before/after table, IFR and speed."""
    from morph_warp.cli.table import format_table
    from morph_warp.pipeline.retry import retry_summary

    lines = []
    if len(result.clips) <= PER_CLIP_ROWS:
        heads = ["clip", "frames", "accepted", "MPJPE mm"] + [f"{h} in -> out" for _, h in COLUMNS]
        rows = [[c.name, int(c.input_joints.shape[0]), _verdict(c), _num(c.mpjpe_mm, 1)]
                + [f"{_num(c.metrics_before.get(k))} -> {_num(c.metrics_after.get(k))}" for k, _ in COLUMNS]
                for c in result.clips]
        lines += [format_table(heads, rows), ""]
    s = result.summary()
    heads = ["mean over clips"] + [h for _, h in COLUMNS] + ["MPJPE mm", "accepted"]
    rows = [["before (input)"] + [_num(s["before"][k]) for k, _ in COLUMNS] + ["-", "-"],
            ["after (selected)"] + [_num(s["after"][k]) for k, _ in COLUMNS]
            + [_num(s["mpjpe_mm_accepted"], 1), f"{s['accepted']}/{s['clips']}"]]
    lines.append(format_table(heads, rows))
    lines.append(f"IFR {100.0 * s['ifr']:.1f}% ({s['rejected']} of {s['clips']} clips kept the input at tau {s['tau_m']:g} m; "
                 f"{s['failed']} failed in simulation); MPJPE column: mean over accepted clips")
    sim_s, wall = result.simulated_seconds(), result.timings["simulate_s"]
    rate = f" ({sim_s / wall:,.1f}x real time)" if wall > 0 else ""
    lines.append(f"simulated {sim_s:.1f} s of motion in {wall:.1f} s{rate} on {result.settings.get('device')}; "
                 f"total {result.timings['total_s']:.1f} s")
    stats = getattr(result, "stats", None) or {}
    retried = retry_summary(result)
    if retried:
        lines.append(retried)
    if stats.get("chunked_clips"):
        lines.append(f"{stats['chunked_clips']} clips longer than {result.settings.get('chunk_s'):g} s simulated in "
                     f"overlapping chunks ({stats['units']} clips and chunks on {stats['worlds']} worlds)")
    return "\n".join(lines)


def run(args) -> int:
    from morph_warp.pipeline import shards
    from morph_warp.pipeline.refine import default_batch

    if args.batch is None:
        args.batch = default_batch(args.device)
    shard = shards.parse_shard(args.shard) if args.shard is not None else shards.shard_from_env()
    if shard is not None:  # a shard writes its own files: those are the ones to check
        args.device = shards.local_device(args.device)
        for name in ("out", "json", "rerun", "usd", "bvh", "humanml3d"):
            if getattr(args, name) is not None:
                setattr(args, name, str(shards.shard_path(getattr(args, name), *shard, directory=name in ("bvh", "humanml3d"))))
    _check_arguments(args)  # before the heavy imports below (torch, Newton: seconds), so a bad flag is refused at once

    from tqdm import tqdm

    from morph_warp.cli.common import expand_inputs
    from morph_warp.kernels.runtime import init_warp
    from morph_warp.pipeline.policy import load_policy
    from morph_warp.pipeline import chunks
    from morph_warp.pipeline.refine import input_up_axis, read_inputs
    from morph_warp.pipeline.refine_outputs import write_outputs
    from morph_warp.pipeline.retry import placements, refine_with_retries, retry_settings
    from morph_warp.devices import check_device

    checkpoint = _checkpoint(args)
    init_warp()  # no Warp banner or module-load lines around the progress bar
    check_device(args.device)
    motions = read_inputs(expand_inputs(args.inputs), args.format, args.fps)
    up_axis = input_up_axis(motions) if args.keep_convention else "Z"
    policy = load_policy(checkpoint, device=args.device)
    chunk_s = args.chunk_seconds or None
    hz = float(policy.env_config.control_hz)
    chunks.chunk_frames(chunk_s, args.chunk_overlap_seconds, hz)  # bad chunk settings: exit 2 before any work
    world_count, meta_extra, clip_ids = None, None, None
    if shard is not None:
        indices = shards.shard_indices(len(motions), *shard, args.batch)
        meta_extra = {shards.SHARD_KEY: shards.shard_record(*shard, len(motions), indices, shards.inputs_digest(motions))}
        # the unsharded run's env size: min(batch, clips and chunks of every clip, in every placement)
        world_count = min(args.batch, chunks.unit_count(motions, hz, chunk_s, args.chunk_overlap_seconds)
                          * placements(args.retries, args.retry_mode, args.tau))
        motions = [motions[k] for k in indices]
        clip_ids = indices  # the retries' moves are drawn per clip of the whole input: the unsharded run's
        if not motions:
            from morph_warp import __version__
            from morph_warp.pipeline.refine import run_settings

            meta = {**run_settings(policy, args.device, args.batch, args.seed, args.tau, world_count, chunk_s,
                                   args.chunk_overlap_seconds), **retry_settings(args.retries, args.retry_mode), "ifr": None, "up_axis": up_axis,
                    "morph_warp_version": __version__, **meta_extra}
            print(f"shard {shard[0]}/{shard[1]} holds no clips; wrote {shards.write_empty_shard(args.out, meta, up_axis)}")
            return 0

    bars = {}

    def progress(stage: str, count: int) -> None:
        if stage not in bars:
            for bar in bars.values():
                bar.close()
            bars[stage] = tqdm(total=len(motions), desc=STAGES.get(stage, stage), unit="clip",
                               file=sys.stderr, leave=False, dynamic_ncols=True)
        bars[stage].update(count)

    def on_retry(attempt: int, clips: int) -> None:
        for bar in bars.values():
            bar.close()
        bars["retry"] = tqdm(total=clips, desc=f"retry {attempt}, rejected clips moved", unit="clip", file=sys.stderr,
                             leave=False, dynamic_ncols=True)

    try:
        result = refine_with_retries(motions, policy, retries=args.retries, seed=args.seed, device=args.device,
                                     batch=args.batch, tau_m=args.tau, record=args.rerun is not None, progress=progress,
                                     world_count=world_count, chunk_s=chunk_s, chunk_overlap_s=args.chunk_overlap_seconds,
                                     warn=lambda line: tqdm.write(line, file=sys.stderr), workers=args.workers,
                                     on_retry=on_retry, mode=args.retry_mode, clip_ids=clip_ids)
    finally:
        for bar in bars.values():
            bar.close()
    written = write_outputs(result, args.out, up_axis=up_axis, json_path=args.json, rerun=args.rerun, usd=args.usd,
                            bvh=args.bvh, humanml3d=args.humanml3d, meta_extra=meta_extra)
    print(format_report(result))
    extra = [str(written[k]) for k in ("json", "rerun", "usd") if k in written]
    extra += [f"{len(written[k])} files in {getattr(args, k)}" for k in ("bvh", "humanml3d") if k in written]
    print(f"wrote {written['out']}" + (f" ({up_axis}-up)" if up_axis != "Z" else "") + (", " + ", ".join(extra) if extra else ""))
    return 0
