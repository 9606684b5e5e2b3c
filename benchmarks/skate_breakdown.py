"""How much of refine's Skate is feet sliding, and how much the contact point rolling along the sole?

    python benchmarks/skate_breakdown.py --set walks=REFINED_WALKS.npz --set shared=REFINED_SHARED.npz \
        --name skate_breakdown

Skate (``morph_warp.metrics.physical``) follows the *lowest point* of each foot/toe shape: the mean horizontal
displacement per frame of the points within eps (5 mm) of the floor in both frames. When a simulated foot rolls from
heel to toe, that lowest point travels along the sole while no part of the foot slides on the floor, and Skate
counts the travel. This benchmark splits every counted displacement q_{t+1} - q_t of a lowest point q into

- **slip**: the displacement of the *material* point of the foot that was lowest at frame t, carried rigidly by its
  body's motion to frame t+1: ``p_{t+1} + R_{t+1} R_t^T (q_t - p_t) - q_t`` (body origin p, rotation R). A foot that
  rolls without sliding leaves it near 0; a foot that slides flat moves it by the slide;
- **roll**: the rest, ``q_{t+1} - carried``: how far the contact point moved over the foot's surface.

Each part is aggregated exactly as Skate is (per transition the mean over the qualifying points, 0 where none
qualifies; then the mean over transitions), so ``skate_mm`` here equals the refine report's Skate of the same motion,
and slip + roll >= skate (the triangle inequality: the parts are lengths of two vectors that sum to the counted
one). Inputs: ``morph-warp refine`` outputs; only accepted clips are measured: their refined motion, and the input as
the file holds it (joints only, posed by inverse kinematics), both posed as refine's metrics pose them
(``morph_warp.motion.kinematics.pose_bodies``). The refined Skate equals the report's; the input's equals the
report's "before" Skate for inputs of joints only (generator outputs). An input that carried rotations (the
procedural clips) was posed by them in refine, and here by inverse kinematics of its joints, which turns the feet a
little (more roll): the table's last column shows the report's value beside it.
Writes ``benchmarks/results/<--name>.json``.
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

from morph_warp.kernels.skate import CONTACT_EPS_M, contact_mean_step  # noqa: E402
from morph_warp.motion import quat  # noqa: E402
from morph_warp.motion.surface import foot_lowest_points  # noqa: E402


def skate_parts(shapes, body_transforms: np.ndarray, eps: float = CONTACT_EPS_M) -> dict[str, np.ndarray]:
    """Per transition t -> t+1: Skate and its slip and roll parts (module docstring).

    Args:
        shapes: ``BodyShapes`` of the posed bodies (its ``foot`` names the 4 foot/toe shapes).
        body_transforms: (T, B, 7) body frames (px, py, pz, qx, qy, qz, qw), world Z-up metres.
        eps: contact threshold on the lowest points' heights, metres.

    Returns:
        ``skate``, ``slip``, ``roll``: (T-1,) float64 metres per frame; ``contact``: (T-1,) number of qualifying points.
    """
    bt = np.asarray(body_transforms, dtype=np.float64)
    q = foot_lowest_points(shapes, bt)  # (T, K, 3) with h as z
    body = np.asarray(shapes.body)[np.asarray(shapes.foot)]
    p = bt[:, body, :3]  # (T, K, 3) origin of each foot shape's body
    r = quat.normalize(bt[:, body, 3:])
    # the points as points of the world (z = h, the floor at 0), expressed in their bodies' frames at t
    local = quat.rotate(quat.conjugate(r[:-1]), q[:-1] - p[:-1])
    carried = p[1:] + quat.rotate(r[1:], local)
    ok = (q[:-1, :, 2] <= eps) & (q[1:, :, 2] <= eps)  # (T-1, K)
    return {"skate": contact_mean_step(q[1:] - q[:-1], ok), "slip": contact_mean_step(carried - q[:-1], ok),
            "roll": contact_mean_step(q[1:] - carried, ok), "contact": ok.sum(axis=1)}


def clip_breakdown(motion) -> dict:
    """Skate, slip and roll (mm per frame, means over transitions) of one motion with rotations, and the share of
    transitions with a foot point in contact."""
    from morph_warp.motion.body_shapes import smpl_body_shapes
    from morph_warp.motion.kinematics import pose_bodies

    parts = skate_parts(smpl_body_shapes(motion.skeleton), pose_bodies(motion))
    return {"skate_mm": 1000.0 * float(parts["skate"].mean()), "slip_mm": 1000.0 * float(parts["slip"].mean()),
            "roll_mm": 1000.0 * float(parts["roll"].mean()), "contact_share": float((parts["contact"] > 0).mean())}


def set_breakdown(path: Path) -> dict:
    """Per accepted clip of a refine output: the breakdown of its refined motion and the report's Skate of it, and
    (keys ``input_*``) those of its input; and their means."""
    from morph_warp.motion.formats import refined
    from morph_warp.motion.motion import Motion

    data = refined.read_refined(path)
    clips = {}
    for clip in data.clips:
        if not clip.accepted:
            continue
        row = clip_breakdown(clip.refined_motion())
        row["report_skate_mm"] = float(clip.metrics_refined["skate_mm"])
        given = clip_breakdown(Motion(joints=clip.input_joints, fps=clip.fps, name=clip.name))
        row.update({f"input_{k}": v for k, v in given.items()})
        row["input_report_skate_mm"] = float(clip.metrics_before["skate_mm"])
        clips[clip.name] = row
    keys = ("skate_mm", "slip_mm", "roll_mm", "contact_share", "report_skate_mm")
    keys = keys + tuple(f"input_{k}" for k in keys)
    mean = {k: float(np.mean([c[k] for c in clips.values()])) if clips else None for k in keys}
    return {"path": str(path), "clips_total": len(data.clips), "accepted": len(clips), "mean": mean, "clips": clips}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--set", required=True, action="append", type=_report.named_path, metavar="NAME=PATH",
                    help="a morph-warp refine output (.npz), named for the table (repeatable)")
    ap.add_argument("--name", default="skate_breakdown", help="results file benchmarks/results/NAME.json")
    args = ap.parse_args(argv)

    sets = {name: set_breakdown(path) for name, path in args.set}
    header = ["set", "accepted", "motion", "Skate mm/frame", "slip mm/frame", "roll mm/frame", "slip / Skate",
              "frames in contact", "report Skate"]
    rows = []
    for name, s in sets.items():
        m = s["mean"]
        if not s["accepted"]:
            rows.append([name, f"0/{s['clips_total']}"] + ["-"] * 7)
            continue
        for which, pre in (("input", "input_"), ("refined", "")):
            rows.append([name, f"{s['accepted']}/{s['clips_total']}", which] + [m[pre + k] for k in ("skate_mm", "slip_mm", "roll_mm")]
                        + [m[pre + "slip_mm"] / m[pre + "skate_mm"] if m[pre + "skate_mm"] else 0.0,
                           m[pre + "contact_share"], m[pre + "report_skate_mm"]])
    _report.print_table(header, rows)
    _report.write_result(args.name, {"sets": sets, "eps_m": CONTACT_EPS_M, "environment": _report.environment("cpu")})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
