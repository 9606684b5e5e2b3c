"""``morph-warp eval``: physical-plausibility metrics of motion files."""

from __future__ import annotations

import json

from morph_warp.cli.common import DefaultsHelpFormatter, add_input_arguments, check_writable, expand_inputs, progress

HELP = "print Penetrate, Float, Skate, PFC, jitter, bone-length std (and MPJPE to --ref) per clip"

COLUMNS = (
    ("penetrate_mm", "pen mm"),
    ("float_mm", "float mm"),
    ("skate_mm", "skate mm"),
    ("pfc", "PFC"),
    ("jitter", "jitter m/s3"),
    ("bone_std_mm", "bone std mm"),
    ("ik_residual_mm", "IK res mm"),
)


def add_parser(sub) -> None:
    p = sub.add_parser(
        "eval",
        help=HELP,
        description=HELP + ". Metrics are measured on the simulated humanoid's collision shapes posed by "
        "each motion (definitions: README, 'Metrics').",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument("files", nargs="+", metavar="FILE", help="motion files or directories (any supported format)")
    p.add_argument("--ref", nargs="+", metavar="FILE", default=None,
                   help="reference motion file(s); clips are paired with the inputs in order and MPJPE (mm) is reported")
    p.add_argument("--json", metavar="OUT", default=None, help="also write the per-clip metrics and the mean as JSON")
    p.add_argument("--device", default="cpu", help="Warp device for the metric kernels (cpu, cuda, cuda:0)")
    add_input_arguments(p)
    p.set_defaults(func=run)


def _read_all(paths, fmt, fps):
    from morph_warp.motion.formats import read_motions

    clips = []
    for path in progress(paths, len(paths), "reading"):
        clips += read_motions(path, format=fmt, fps=fps)
    return clips


def run(args) -> int:
    import numpy as np

    from morph_warp.atomic import write_text_atomic
    from morph_warp.cli.table import format_table
    from morph_warp.errors import InputError
    from morph_warp.metrics import motion_metrics, mpjpe_mm
    from morph_warp.devices import check_warp_device
    from morph_warp.metrics.physical import MIN_FRAMES

    if args.json:
        check_writable(args.json, "--json")
    check_warp_device(args.device)  # the metric kernels' device: Warp's alone (no torch here)
    clips = _read_all(expand_inputs(args.files), args.format, args.fps)
    for clip in clips:
        if clip.frame_count < MIN_FRAMES:
            raise InputError(clip.name, f"clip has {clip.frame_count} frames; eval needs at least {MIN_FRAMES}")
    refs = _read_all(expand_inputs(args.ref), args.format, args.fps) if args.ref else None
    if refs is not None and len(refs) != len(clips):
        raise InputError("--ref", f"{len(refs)} reference clips for {len(clips)} input clips")

    results = []
    for i, clip in enumerate(progress(clips, len(clips), "eval")):
        m = motion_metrics(clip, device=args.device)
        if refs is not None:
            m["mpjpe_mm"] = mpjpe_mm(clip.joints, refs[i].joints, device=args.device)
        results.append({"name": clip.name, "frames": clip.frame_count, "fps": clip.fps, **m})

    keys = [k for k, _ in COLUMNS] + (["mpjpe_mm"] if refs is not None else [])
    heads = [h for _, h in COLUMNS] + (["MPJPE mm"] if refs is not None else [])
    rows = [[r["name"], r["frames"]] + [float(r[k]) for k in keys] for r in results]
    mean = {k: float(np.mean([r[k] for r in results])) for k in keys}
    rows.append(["mean", sum(r["frames"] for r in results)] + [mean[k] for k in keys])
    print(format_table(["clip", "frames"] + heads, rows))
    if args.json:
        write_text_atomic(args.json, json.dumps({"clips": results, "mean": mean}, indent=2) + "\n")
    return 0
