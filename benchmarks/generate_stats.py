"""How varied and how clean the procedural set is (issue 5): per label, the distribution of root
speeds, pelvis heights and joint-angle ranges, the number of distinct captions, and the physical
metrics of the clean clips.

    python benchmarks/generate_stats.py --per-label 20

For each category, ``--per-label`` clean clips of ``--seconds`` are generated (seed ``--seed``, clip
``i`` of category ``k`` uses the seed words (seed, k * 100000 + i)). Per clip:

- root speed: horizontal speed of the pelvis, ``|root_xy[t+1] - root_xy[t]| * fps`` (m/s); its clip
  mean and clip peak (95th percentile over frames);
- pelvis height: clip mean, min and max of the root's z (m);
- joint-angle range: for each joint group (hip, knee, ankle, spine = spine1-3, shoulder, elbow) and
  hinge axis, max - min over the clip of the humanoid's hinge angle (degrees, ``sim.joint_coords``
  decomposition), averaged over the group's joints; the largest axis is reported;
- metrics (``morph_warp.metrics.motion_metrics``): Penetrate, Float, Skate, jitter.

Over the clips of a label the 10th/50th/90th percentiles are reported. Then the artifact
signatures: every artifact of ``morph_warp.motion.artifacts`` at its default strength is applied to
the first ``--artifact-clips`` clips of every label, and the mean metrics are compared with the same
clips clean. Writes ``benchmarks/results/<--name>.json`` and prints both tables.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import _report  # noqa: E402

GROUPS = {"hip": (1, 2), "knee": (4, 5), "ankle": (7, 8), "spine": (3, 6, 9), "shoulder": (16, 17), "elbow": (18, 19)}


def _percentiles(values) -> dict:
    v = np.asarray(values, dtype=np.float64)
    return {"p10": float(np.percentile(v, 10)), "p50": float(np.percentile(v, 50)), "p90": float(np.percentile(v, 90)),
            "mean": float(v.mean())}


def clip_stats(motion) -> dict:
    """Speed, height and joint-angle-range numbers of one clip with rotations (module docstring)."""
    from morph_warp.motion.procedural.rig import rotations_to_angles

    root = motion.root_translation.astype(np.float64)
    speed = np.linalg.norm(np.diff(root[:, :2], axis=0), axis=-1) * motion.fps
    angles = np.rad2deg(rotations_to_angles(motion.rotations[:, 1:].astype(np.float64), np.arange(1, 24)))
    ranges = angles.max(axis=0) - angles.min(axis=0)  # (23, 3)
    out = {
        "speed_mean": float(speed.mean()),
        "speed_peak": float(np.percentile(speed, 95)),
        "height_mean": float(root[:, 2].mean()),
        "height_min": float(root[:, 2].min()),
        "height_max": float(root[:, 2].max()),
    }
    for group, joints in GROUPS.items():
        out[f"range_{group}_deg"] = float(ranges[[j - 1 for j in joints]].mean(axis=0).max())
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--per-label", type=int, default=20, help="clips per category")
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--fps", type=float, default=30.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--artifact-clips", type=int, default=2, help="clips per label for the artifact table")
    parser.add_argument("--name", default="generate_stats")
    args = parser.parse_args(argv)

    from morph_warp.metrics import motion_metrics
    from morph_warp.motion.procedural.compose import CATEGORIES, build_clip, clip_rng, sample_spec

    labels = {}
    rows = []
    sample = []  # clean clips for the artifact table
    for k, category in enumerate(CATEGORIES):
        per_clip, captions = [], set()
        for i in range(args.per_label):
            spec = sample_spec(clip_rng(args.seed, k * 100_000 + i), category, args.seconds, args.fps)
            motion = build_clip(spec)
            if i < args.artifact_clips:
                sample.append(motion)
            m = motion_metrics(motion)
            per_clip.append({**clip_stats(motion), "penetrate_mm": m["penetrate_mm"], "float_mm": m["float_mm"],
                             "skate_mm": m["skate_mm"], "jitter": m["jitter"]})
            captions.add(spec.label)
        keys = per_clip[0].keys()
        summary = {key: _percentiles([c[key] for c in per_clip]) for key in keys}
        labels[category] = {"clips": args.per_label, "distinct_captions": len(captions),
                            "example_captions": sorted(captions)[:3], **summary}
        s = summary
        rows.append([category, s["speed_mean"]["p10"], s["speed_mean"]["p50"], s["speed_mean"]["p90"],
                     s["height_min"]["p50"], s["height_max"]["p50"], s["range_hip_deg"]["p50"],
                     s["range_knee_deg"]["p50"], s["range_shoulder_deg"]["p50"], s["range_elbow_deg"]["p50"],
                     s["float_mm"]["mean"], s["penetrate_mm"]["mean"], s["skate_mm"]["mean"], len(captions)])
        print(f"{category}: done", flush=True)
    signatures = artifact_signatures(sample, args.seed)
    payload = {**_report.environment("cpu"), "per_label": args.per_label, "seconds": args.seconds, "fps": args.fps,
               "seed": args.seed, "labels": labels, "artifact_clips": len(sample), "artifact_signatures": signatures}
    path = _report.write_result(args.name, payload)
    print(_report.format_table(
        ["label", "v p10", "v p50", "v p90", "z min", "z max", "hip deg", "knee deg", "shoulder deg", "elbow deg",
         "float mm", "pen mm", "skate mm", "captions"], rows))
    print("speeds m/s (clip means), pelvis heights m (medians of clip min/max), angle ranges degrees (medians)")
    keys = ("penetrate_mm", "float_mm", "skate_mm", "jitter", "bone_std_mm")
    print(_report.format_table(
        ["artifact", "strength", "pen mm", "float mm", "skate mm", "jitter m/s3", "bone std mm", "frames"],
        [[r["artifact"], f"{r['strength']:g} {r['unit']}".strip(), *[r[k] for k in keys], r["frames"]]
         for r in signatures]))
    print(f"artifacts at their default strengths on {len(sample)} clips (means); wrote {path}")
    return 0


def artifact_signatures(clips, seed: int) -> list:
    """Mean metrics of ``clips`` clean and with each artifact at its default strength."""
    from morph_warp.metrics import motion_metrics
    from morph_warp.motion.artifacts import ARTIFACTS, ORDER, apply_artifacts

    keys = ("penetrate_mm", "float_mm", "skate_mm", "jitter", "bone_std_mm")
    rows = []
    for name in ("clean",) + ORDER:
        metrics, frames = [], 0
        for i, clip in enumerate(clips):
            noisy = clip if name == "clean" else apply_artifacts(
                clip, {name: ARTIFACTS[name].default}, np.random.default_rng([seed, i, 2]))
            metrics.append(motion_metrics(noisy))
            frames += noisy.frame_count
        rows.append({"artifact": name, "strength": 0.0 if name == "clean" else ARTIFACTS[name].default,
                     "unit": "" if name == "clean" else ARTIFACTS[name].unit, "frames": frames,
                     **{k: float(np.mean([m[k] for m in metrics])) for k in keys}})
    return rows


if __name__ == "__main__":
    raise SystemExit(main())
