"""``morph-warp generate``: a procedural set of varied, labelled motion clips, clean or with
generator-like artifacts."""

from __future__ import annotations

from morph_warp.cli.common import DefaultsHelpFormatter

HELP = "generate procedural motion clips (walking, running, jumps, kicks, gestures, dance, ...) with text labels"

ARTIFACT_HELP = (
    "artifacts to add: 'none' (clean clips), 'random' (a random mix per clip, --clean-share of them clean), "
    "or NAME[=STRENGTH] ... applied to every clip. Names and units: fps_mismatch (ratio; 1.5 = 20 fps data "
    "labelled 30), lean (degrees), jitter (rad), skate (m/s extra root speed), root_jump (m), float (m), "
    "sink (m), drift (m, linear height drift), bone_drift (relative bone-length variation)"
)


def add_parser(sub) -> None:
    from morph_warp.motion.procedural.compose import CATEGORIES

    p = sub.add_parser(
        "generate",
        help=HELP,
        description=HELP + ". Motions are joint rotations on the SMPL skeleton inside the simulated humanoid's "
        "joint limits, with planted feet and the body on the floor; artifacts are added afterwards and recorded "
        "per clip in manifest.json.",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output directory (clips/, or HumanML3D's new_joints/ + texts/ + all.txt; and manifest.json)")
    p.add_argument("--count", type=int, required=True, metavar="N", help="number of clips")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="random seed (clip i depends only on the seed and i)")
    p.add_argument("--labels", nargs="+", metavar="CATEGORY", default=None,
                   help="categories to draw from, uniformly (default: all): " + ", ".join(CATEGORIES))
    p.add_argument("--artifacts", nargs="+", metavar="SPEC", default=["none"], help=ARTIFACT_HELP)
    p.add_argument("--clean-share", type=float, default=0.2, help="with --artifacts random: share of clean clips")
    p.add_argument("--format", choices=("ours", "humanml3d"), default="ours",
                   help="ours: morph-warp .npz with rotations; humanml3d: joints .npy (Y-up, 20 fps) and texts")
    p.add_argument("--seconds", type=float, default=10.0, help="clip duration, seconds (>= 4)")
    p.add_argument("--fps", type=float, default=None, help="frame rate (default: 30 for ours, 20 for humanml3d)")
    p.add_argument("--workers", type=int, default=1, help="worker processes")
    p.add_argument("--overwrite", action="store_true", help="write into a directory that already holds a set")
    p.set_defaults(func=run)


def _artifacts(specs, clean_share):
    from morph_warp.errors import InputError
    from morph_warp.motion.artifacts import parse_artifacts

    words = [s.strip() for s in specs]
    if words == ["none"]:
        return {}
    if words == ["random"]:
        if not 0.0 <= clean_share <= 1.0:
            raise InputError("--clean-share", f"must be in [0, 1], got {clean_share}")
        return "random"
    if "none" in words or "random" in words:
        raise InputError("--artifacts", "'none' and 'random' stand alone")
    try:
        return parse_artifacts(words)
    except ValueError as err:
        raise InputError("--artifacts", str(err)) from None


def run(args) -> int:
    import collections
    import sys
    from pathlib import Path

    from morph_warp.cli.common import progress
    from morph_warp.errors import InputError
    from morph_warp.motion.procedural.compose import CATEGORIES, MIN_SECONDS
    from morph_warp.motion.procedural.dataset import HUMANML3D_FPS, SetConfig, generate_set

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError(out, "exists and is not a directory")
    if (out / "manifest.json").exists() and not args.overwrite:
        raise InputError(out, "already holds a generated set (manifest.json); pass --overwrite to replace it")
    if args.count < 1:
        raise InputError("--count", f"must be >= 1, got {args.count}")
    if not args.seconds >= MIN_SECONDS:
        raise InputError("--seconds", f"must be >= {MIN_SECONDS:g}, got {args.seconds}")
    if args.workers < 1:
        raise InputError("--workers", f"must be >= 1, got {args.workers}")
    categories = tuple(args.labels) if args.labels else CATEGORIES
    unknown = [c for c in categories if c not in CATEGORIES]
    if unknown:
        raise InputError("--labels", f"unknown categor{'y' if len(unknown) == 1 else 'ies'} {', '.join(unknown)} "
                         f"(known: {', '.join(CATEGORIES)})")
    fps = args.fps if args.fps is not None else (HUMANML3D_FPS if args.format == "humanml3d" else 30.0)
    if not fps > 0:
        raise InputError("--fps", f"must be > 0, got {fps}")
    if args.format == "humanml3d" and fps != HUMANML3D_FPS:
        raise InputError("--fps", f"HumanML3D joint files are read as {HUMANML3D_FPS:g} fps; "
                         "use --fps 20 or --format ours")
    config = SetConfig(out=out, count=args.count, seed=args.seed, categories=categories, seconds=args.seconds,
                       fps=fps, artifacts=_artifacts(args.artifacts, args.clean_share), clean_share=args.clean_share,
                       format=args.format)
    manifest = generate_set(config, workers=args.workers,
                            progress=lambda it, total: progress(it, total, "generating"))
    clips = manifest["clips"]
    frames = sum(c["frames"] for c in clips)
    per_cat = collections.Counter(c["category"] for c in clips)
    with_art = sum(1 for c in clips if c["artifacts"])
    took = manifest["seconds_taken"]
    print(f"wrote {len(clips)} clips ({frames} frames, {with_art} with artifacts) to {out} in {took:.1f} s "
          f"({len(clips) / max(took, 1e-9):.1f} clips/s)")
    print("categories: " + ", ".join(f"{k} {v}" for k, v in sorted(per_cat.items())))
    print(f"manifest: {out / 'manifest.json'}", file=sys.stderr)
    return 0
