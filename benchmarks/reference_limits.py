"""How far the training references lie outside the humanoid's joint limits, what that costs in body error, and how
often their hinge angles jump between frames.

    python benchmarks/reference_limits.py --set shared=DATA/mdm_dance,DATA/mdm_text --set proc=PROC/clips

Each clip is loaded and preprocessed as `morph-warp train` does and turned into its reference (hinge
angles on the Euler branch nearest the limits, `sim.reference.prepare_clip`). The simulated hinges cannot
leave their limits, and the PD targets are clipped into them, so even a perfect imitation of the clipped
reference misses the reference's bodies. Per clip: the share of hinge samples outside their limits, the mean
summed excess per joint and frame (degrees), and the mean body-origin distance (mm) between the reference and
the same frames with every hinge clipped into its limits (forward kinematics of the clipped angles): a floor
under the position error a policy can reach on that clip. Also the share of frame steps (1 / control rate) in which
some hinge angle moves more than ``JUMP_RAD``: the PD targets then jump, which the simulated joints cannot follow;
split into steps where the joint's rotation itself turns more than ``REAL_TURN_RAD`` (a jump of the motion or of the
IK's choice of turn about a bone) and steps where only the Euler representation jumps (branch or gimbal flips).
Per set: which hinges are outside most often.
Writes ``benchmarks/results/<--name>.json`` and prints a table.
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

JUMP_RAD = 1.0
REAL_TURN_RAD = 0.3


def clip_limit_stats(clip: dict, skeleton, limits: np.ndarray) -> tuple[dict, np.ndarray]:
    """Limit statistics of one prepared reference clip and its (23, 3) per-hinge count of frames outside."""
    from morph_warp.motion import quat
    from morph_warp.motion.joint_coords import (HINGE_JOINT_COUNT, ROOT_COORD_COUNT, joint_q_to_local_rotations,
                                                wrap_angle)
    from morph_warp.motion.kinematics import forward_kinematics

    q = clip["joint_q"]
    hinges = q[:, ROOT_COORD_COUNT:].reshape(len(q), HINGE_JOINT_COUNT, 3)
    lower, upper = limits[..., 0], limits[..., 1]
    excess = np.clip(lower - hinges, 0.0, None) + np.clip(hinges - upper, 0.0, None)
    outside = excess > 1e-6
    clipped = q.copy()
    clipped[:, ROOT_COORD_COUNT:] = np.clip(hinges, lower, upper).reshape(len(q), -1)
    rotations, root = joint_q_to_local_rotations(clipped)
    _, pos = forward_kinematics(rotations, root, skeleton)
    err = np.linalg.norm(pos - clip["body_pos"], axis=-1).mean(-1)

    steps = np.abs(wrap_angle(np.diff(hinges, axis=0))).max(-1)  # (T-1, 23) largest hinge move per body and step
    local, _ = joint_q_to_local_rotations(q)
    turn = quat.angle_between(local[1:, 1:], local[:-1, 1:])
    jumps = steps > JUMP_RAD
    real = jumps & (turn >= REAL_TURN_RAD)
    stats = {"frames": int(len(q)), "hinges_outside": float(outside.mean()),
             "mean_excess_deg": float(np.degrees(excess.sum(-1)).mean()),
             "clipped_body_error_mm": float(1000 * err.mean()), "clipped_body_error_p95_mm": float(1000 * np.percentile(err, 95)),
             "jump_steps": float(jumps.any(-1).mean()) if len(steps) else 0.0,
             "jumps_real": int(real.sum()), "jumps_representation": int((jumps & ~real).sum())}
    return stats, outside.sum(0)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    _report.add_set_argument(ap)
    ap.add_argument("--control-hz", type=float, default=30.0, help="reference rate, as the env's (default 30)")
    ap.add_argument("--top", type=int, default=8, help="hinges listed per set, most often outside first (default 8)")
    ap.add_argument("--name", default="reference_limits", help="results file benchmarks/results/NAME.json")
    args = ap.parse_args()

    from morph_warp.cli.common import expand_inputs
    from morph_warp.motion.joint_coords import default_hinge_axes, default_hinge_limits
    from morph_warp.motion.skeleton import smpl_skeleton
    from morph_warp.pipeline.train import load_motions
    from morph_warp.sim.reference import prepare_clip

    limits, axes, names = default_hinge_limits(), default_hinge_axes(), smpl_skeleton().names
    rows, sets = [], []
    for name, paths in args.set:
        motions = load_motions([str(p) for p in expand_inputs(paths)])
        clips, outside, frames = [], np.zeros(limits.shape[:2]), 0
        for m in motions:
            stats, counts = clip_limit_stats(prepare_clip(m, args.control_hz), m.skeleton, limits)
            clips.append({"name": m.name, **stats})
            outside += counts
            frames += stats["frames"]
        share = outside / max(frames, 1)
        order = np.argsort(-share, axis=None)[: args.top]
        worst = [{"joint": names[j + 1], "axis": "xyz"[axes[j + 1][k]],
                  "limits_deg": np.degrees(limits[j, k]).round(1).tolist(), "frames_outside": float(share[j, k])}
                 for j, k in (np.unravel_index(i, share.shape) for i in order)]
        err = [c["clipped_body_error_mm"] for c in clips]
        summary = {"clips": len(clips), "hinges_outside": float(np.mean([c["hinges_outside"] for c in clips])),
                   "mean_excess_deg": float(np.mean([c["mean_excess_deg"] for c in clips])),
                   "clipped_body_error_mm": float(np.mean(err)), "worst_clip_error_mm": float(np.max(err)),
                   "worst_clip": clips[int(np.argmax(err))]["name"],
                   "jump_steps": float(np.mean([c["jump_steps"] for c in clips])),
                   "jumps_real": sum(c["jumps_real"] for c in clips),
                   "jumps_representation": sum(c["jumps_representation"] for c in clips)}
        sets.append({"set": name, "paths": paths, **summary, "most_outside": worst, "per_clip": clips})
        rows.append([name, summary["clips"], summary["hinges_outside"], summary["mean_excess_deg"],
                     summary["clipped_body_error_mm"], summary["worst_clip_error_mm"], summary["jump_steps"],
                     f"{summary['jumps_real']} / {summary['jumps_representation']}",
                     ", ".join(f"{w['joint']} {w['axis']} {100 * w['frames_outside']:.0f}%" for w in worst[:3])])
    _report.print_table(["set", "clips", "hinge samples outside", "mean excess deg", "clipped body error mm",
                         "worst clip mm", "steps with a hinge jump", "jumps real / repr.", "most often outside"], rows)
    payload = {"benchmark": "reference_limits", **_report.environment("cpu"),
               "settings": {"control_hz": args.control_hz, "jump_rad": JUMP_RAD, "real_turn_rad": REAL_TURN_RAD}, "sets": sets}
    print(f"wrote {_report.write_result(args.name, payload)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
