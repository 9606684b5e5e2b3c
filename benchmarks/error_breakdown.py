"""Where a policy's imitation error lies: each clip simulated from frame 0 with the mean action (as refine does),
its MPJPE split into the root's position error, the error of the pose about the root, and by body and time.

    python benchmarks/error_breakdown.py --checkpoint RUNS/walks8/checkpoint.pt --motions WALKS/clips --device cpu

Per clip: global MPJPE (the eval's and refine's measure), pelvis error (horizontal and vertical), the pelvis's
signed mean error along the reference's direction of travel (negative: it trails), root-relative MPJPE (every
body's offset from the pelvis against the reference's: posture and heading, not drift) and the same after turning
the simulated offsets by the turn between the two hip axes (posture alone); the global MPJPE in the first and last
quarter of the frames it ran (drift grows over a clip); the lateness L (frames) for which the simulation at frame t
is nearest the reference at t - L (-2..4); and over all clips the five bodies with the largest mean error. With
``--bin-seconds S`` also the error in time: the global MPJPE in consecutive windows of S seconds beside the
reference pelvis's horizontal speed (m/s) in each, and the window with the largest error (e.g. a gait start, where
the reference accelerates from standing). Writes ``benchmarks/results/<--name>.json`` and prints a table.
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


def hip_yaw(ref_pos: np.ndarray, left: int, right: int) -> np.ndarray:
    """(F, 24, 3) body origins -> (F,) angle (rad) of the right-to-left hip axis about world Z: the pose's heading up
    to a constant, so the difference of two such angles is the turn between two poses."""
    d = ref_pos[:, left, :2] - ref_pos[:, right, :2]
    return np.arctan2(d[:, 1], d[:, 0])


def rotate_z(v: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """(F, B, 3) vectors turned by (F,) angles (rad) about world Z."""
    from morph_warp.motion import quat

    zeros = np.zeros_like(angle)
    return quat.rotate(quat.from_axis_angle(np.stack([zeros, zeros, angle], -1))[:, None], v)


def pelvis_along_m(sim_pos: np.ndarray, ref_pos: np.ndarray) -> float:
    """Signed mean (m) of the horizontal pelvis error along the reference pelvis's direction of travel (central
    differences); negative when the simulation trails. Frames where the reference stands still count as 0."""
    step = np.gradient(ref_pos[:, 0, :2], axis=0) if len(ref_pos) > 1 else np.zeros((len(ref_pos), 2))
    length = np.linalg.norm(step, axis=-1, keepdims=True)
    direction = np.divide(step, length, out=np.zeros_like(step), where=length > 1e-9)
    return float(((sim_pos[:, 0, :2] - ref_pos[:, 0, :2]) * direction).sum(-1).mean())


def best_lag_frames(sim_pos: np.ndarray, ref_pos: np.ndarray, lags=range(-2, 5), margin: int = 5) -> int:
    """The L in ``lags`` with the least MPJPE between the simulation at frame t and the reference at t - L, over
    t in [max(L, 0) + margin, F - margin) (F: simulated frames); 0 when the clip is too short for that."""
    frames = len(sim_pos)
    best, best_err = 0, np.inf
    for lag in lags:
        t = np.arange(max(lag, 0) + margin, frames - margin)
        if len(t) == 0 or (t - lag).min() < 0:
            continue
        e = float(np.linalg.norm(sim_pos[t] - ref_pos[t - lag], axis=-1).mean())
        if e < best_err:
            best, best_err = lag, e
    return best


def time_profile(sim_pos: np.ndarray, ref_pos: np.ndarray, frames_per_bin: int) -> dict:
    """The error in time of one simulated clip.

    Args:
        sim_pos, ref_pos: (F, 24, 3) simulated and reference body origins of the same frames, world Z-up, m.
        frames_per_bin: frames per window (>= 1); the last window may be shorter.

    Returns:
        dict: ``mpjpe_mm`` (the global MPJPE of each window, mm), ``ref_step_m`` (the reference pelvis's mean
        horizontal step from the frame before, in each window, m a frame: times the frame rate for m/s; 0 for the
        first frame), ``worst_bin`` (index of the window with the largest error; None for no frames).
    """
    err = np.linalg.norm(sim_pos - ref_pos, axis=-1).mean(-1)  # (F,)
    step = np.zeros(len(ref_pos))
    step[1:] = np.linalg.norm(np.diff(ref_pos[:, 0, :2], axis=0), axis=-1)
    starts = range(0, len(err), frames_per_bin)
    mpjpe = [1000 * float(err[i:i + frames_per_bin].mean()) for i in starts]
    speed = [float(step[i:i + frames_per_bin].mean()) for i in starts]
    return {"mpjpe_mm": mpjpe, "ref_step_m": speed, "worst_bin": int(np.argmax(mpjpe)) if mpjpe else None}


def breakdown(sim_pos: np.ndarray, ref_pos: np.ndarray, left: int, right: int) -> dict:
    """Error split of one simulated clip.

    Args:
        sim_pos: (F, 24, 3) simulated body origins, world Z-up, m.
        ref_pos: (F, 24, 3) reference body origins of the same frames.
        left, right: body indices of the left and right hips (their axis gives each pose's heading).

    Returns:
        dict of mm values: ``global``, ``pelvis_xy``, ``pelvis_z``, ``pelvis_along`` (:func:`pelvis_along_m`),
        ``root_relative``, ``posture`` (root-relative after aligning the headings), ``first_quarter``,
        ``last_quarter``, ``per_body`` (24 mean errors); and ``lag_frames`` (:func:`best_lag_frames`).
    """
    err = np.linalg.norm(sim_pos - ref_pos, axis=-1)  # (F, 24)
    rel_sim = sim_pos - sim_pos[:, :1]
    rel_ref = ref_pos - ref_pos[:, :1]
    turn = hip_yaw(ref_pos, left, right) - hip_yaw(sim_pos, left, right)
    aligned = rotate_z(rel_sim, turn)
    quarter = max(1, len(err) // 4)
    return {
        "global": 1000 * float(err.mean()),
        "pelvis_xy": 1000 * float(np.linalg.norm(sim_pos[:, 0, :2] - ref_pos[:, 0, :2], axis=-1).mean()),
        "pelvis_z": 1000 * float(np.abs(sim_pos[:, 0, 2] - ref_pos[:, 0, 2]).mean()),
        "pelvis_along": 1000 * pelvis_along_m(sim_pos, ref_pos),
        "root_relative": 1000 * float(np.linalg.norm(rel_sim - rel_ref, axis=-1).mean()),
        "posture": 1000 * float(np.linalg.norm(aligned - rel_ref, axis=-1).mean()),
        "first_quarter": 1000 * float(err[:quarter].mean()),
        "last_quarter": 1000 * float(err[-quarter:].mean()),
        "per_body": (1000 * err.mean(axis=0)).tolist(),
        "lag_frames": best_lag_frames(sim_pos, ref_pos),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    _report.add_rollout_arguments(ap)
    ap.add_argument("--bin-seconds", type=float, default=None,
                    help="also print and keep each clip's MPJPE in windows of this many seconds, beside the reference "
                         "pelvis's speed (default: off)")
    ap.add_argument("--name", default="error_breakdown", help="results file benchmarks/results/NAME.json")
    args = ap.parse_args()
    if args.bin_seconds is not None and not (np.isfinite(args.bin_seconds) and args.bin_seconds > 0):
        ap.error("--bin-seconds must be a finite number > 0")

    from morph_warp.motion.skeleton import smpl_skeleton

    policy, reference, sims = _report.simulate_from_args(args)
    names = list(smpl_skeleton().names)
    left, right = names.index("left_hip"), names.index("right_hip")

    hz = policy.env_config.control_hz
    per_bin = None if args.bin_seconds is None else max(1, int(round(args.bin_seconds * hz)))
    rows, clips, per_body, profile_rows = [], {}, [], []
    keys = ("global", "pelvis_xy", "pelvis_z", "pelvis_along", "root_relative", "posture", "first_quarter", "last_quarter")
    for name, sim in zip(reference.names, sims):
        frames = sim.body_q.shape[0]
        sim_pos = sim.body_q[:, :, :3].astype(np.float64)
        ref_pos = sim.reference_pos[:frames].astype(np.float64)
        b = breakdown(sim_pos, ref_pos, left, right)
        b["completed"] = not sim.failed
        b["survived"] = frames / sim.reference_pos.shape[0]
        clips[name] = b
        per_body.append(b["per_body"])
        rows.append([name, "yes" if b["completed"] else "no", f"{b['survived']:.2f}"] + [f"{b[k]:.1f}" for k in keys]
                    + [b["lag_frames"]])
        if per_bin is not None:
            tp = time_profile(sim_pos, ref_pos, per_bin)
            tp["ref_speed_m_s"] = [v * hz for v in tp.pop("ref_step_m")]
            tp["bin_seconds"] = seconds = per_bin / hz
            b["time_profile"] = tp
            w = tp["worst_bin"]
            if w is not None:
                profile_rows.append([name, f"{w * seconds:.2f}-{(w + 1) * seconds:.2f}", f"{tp['mpjpe_mm'][w]:.1f}",
                                     " ".join(f"{v:.0f}" for v in tp["mpjpe_mm"]),
                                     " ".join(f"{v:.1f}" for v in tp["ref_speed_m_s"])])
    mean = {k: float(np.mean([c[k] for c in clips.values()])) for k in keys}
    rows.append(["mean", f"{np.mean([c['completed'] for c in clips.values()]):.2f}",
                 f"{np.mean([c['survived'] for c in clips.values()]):.2f}"] + [f"{mean[k]:.1f}" for k in keys]
                + [f"{np.mean([c['lag_frames'] for c in clips.values()]):.1f}"])
    _report.print_table(["clip", "completed", "survived", "MPJPE mm", "pelvis xy", "pelvis z", "pelvis along travel",
                         "root-relative", "posture (yaw aligned)", "first quarter", "last quarter", "lag (frames)"], rows)
    if per_bin is not None:
        _report.print_table(["clip", "worst window s", "its MPJPE mm", f"MPJPE mm per {per_bin / hz:g} s",
                             "reference pelvis speed m/s per window"], profile_rows)
    body_mean = np.mean(per_body, axis=0)
    worst = [(names[i], round(float(body_mean[i]), 1)) for i in np.argsort(-body_mean)[:5]]
    print("largest mean error by body (mm): " + ", ".join(f"{n} {v}" for n, v in worst))
    payload = {"benchmark": "error_breakdown", **_report.environment(args.device),
               "settings": {"checkpoint": Path(args.checkpoint).name, "batch": args.batch, "bin_seconds": args.bin_seconds,
                            "motions": [Path(p).name for p in args.motions]},
               "mean_mm": mean, "worst_bodies_mm": worst, "body_names": names,
               "per_body_mean_mm": body_mean.tolist(), "clips": clips}
    print(f"wrote {_report.write_result(args.name, payload)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
