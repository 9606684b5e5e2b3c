"""Do the procedural runs fall because they start too fast? The same held-out runs with longer start ramps.

    python benchmarks/run_start_ramp.py --checkpoint assets/default_policy.pt --rise 0.9 2.0 --count 8

Takes the first ``--count`` clips of category "run" of ``morph-warp generate --count 200 --seed SEED`` (the held-out
set; seed 2), rebuilds each without artifacts (``generate_clip``) once per ``--rise``: the seconds of its pace ramp
from rest to full speed (``motion.procedural.gait.RISE_S["run"]``; the generator's is 0.9), and refines every version
with the policy on CPU. Prints, per rise, the clips accepted, the frames each simulated before it failed (or its
length), the peak forward acceleration of the centre of mass and, for the clips that failed, how far the simulated
pelvis was behind the reference's and how high it was when they failed (a fall, or a humanoid left behind), and
writes ``benchmarks/results/<--name>.json`` (per clip also the pelvis's path over the reference's). ``--start-frame``
cuts the clips' first frames off: from frame 60 (2 s) a run starts already at pace.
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


def peak_com_acceleration(joints: np.ndarray, fps: float) -> float:
    """Largest rate of change (m/s^2) of the horizontal speed of the centre of mass of joints (T, J, 3), Z-up."""
    from morph_warp.motion.preprocess import centre_of_mass

    speed = np.linalg.norm(np.gradient(centre_of_mass(joints)[:, :2], axis=0), axis=1) * fps
    return float(np.gradient(speed).max() * fps)


def trailing(body_q: np.ndarray, reference_pos: np.ndarray, skip: int = 20) -> dict:
    """How a simulated clip ended against its reference: ``trail_m`` (the simulated pelvis behind the reference's
    along the reference's direction of travel over the clip so far, at the last simulated frame, metres; negative:
    ahead), ``pelvis_height_m`` and ``reference_pelvis_height_m`` there, and ``path_ratio`` (the simulated pelvis's
    horizontal path length over the reference's, frames ``skip`` to the end; None when too short).

    Args:
        body_q: (T, B, 7) simulated body transforms (body 0 the pelvis), world Z-up metres.
        reference_pos: (>= T, B, 3) the reference's body positions at the same frames.
    """
    n = body_q.shape[0]
    sim, ref = body_q[:, 0, :3], reference_pos[:n, 0, :3]
    travel = ref[-1, :2] - ref[0, :2]
    direction = travel / max(float(np.linalg.norm(travel)), 1e-9)
    path = None
    if n - skip >= 2:
        lengths = [float(np.linalg.norm(np.diff(p[skip:, :2], axis=0), axis=1).sum()) for p in (sim, ref)]
        path = lengths[0] / lengths[1] if lengths[1] > 1e-9 else None
    return {"trail_m": float((ref[-1, :2] - sim[-1, :2]) @ direction), "pelvis_height_m": float(sim[-1, 2]),
            "reference_pelvis_height_m": float(ref[-1, 2]), "path_ratio": path}


def run_indices(seed: int, count: int, set_size: int = 200) -> list[int]:
    """Indices of the first ``count`` "run" clips of a generated set of ``set_size`` clips with ``seed``."""
    from morph_warp.motion.procedural import CATEGORIES, clip_rng

    # a clip's category is the first draw of its generator (``compose.generate_clip``)
    runs = [i for i in range(set_size) if CATEGORIES[int(clip_rng(seed, i).integers(len(CATEGORIES)))] == "run"]
    return runs[:count]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", default="assets/default_policy.pt", help="policy file (default: the bundled one)")
    ap.add_argument("--rise", type=float, nargs="+", default=[0.9, 2.0], help="start ramps to compare, seconds")
    ap.add_argument("--count", type=int, default=8, help="runs of the set (default 8)")
    ap.add_argument("--seed", type=int, default=2, help="seed of the generated set (default 2: the held-out clips)")
    ap.add_argument("--start-frame", type=int, default=0,
                    help="refine each clip from this frame on (default 0; e.g. 60: 2 s in, a run already at pace)")
    ap.add_argument("--name", default="run_start_ramp", help="results file benchmarks/results/NAME.json")
    args = ap.parse_args(argv)

    from morph_warp.kernels.runtime import init_warp

    init_warp()
    from morph_warp.motion.procedural import gait, generate_clip
    from morph_warp.pipeline.policy import load_policy
    from morph_warp.pipeline.refine import refine_motions

    policy = load_policy(args.checkpoint, "cpu")
    indices = run_indices(args.seed, args.count)
    default_rise = gait.RISE_S["run"]
    results, rows = {}, []
    try:
        for rise in args.rise:
            gait.RISE_S["run"] = rise
            clips = [generate_clip(seed=args.seed, index=i) for i in indices]
            clips = [c.frames(args.start_frame, c.frame_count) for c in clips]
            result = refine_motions(clips, policy, device="cpu", batch=len(clips), workers=1)
            results[str(rise)] = [{"name": c.name, "accepted": bool(r.accepted), "simulated_frames": int(r.simulated_frames),
                                   "frames": int(c.frame_count), "mpjpe_mm": float(r.mpjpe_mm),
                                   "peak_com_acceleration": peak_com_acceleration(c.joints, c.fps),
                                   **trailing(sim.body_q, sim.reference_pos)}
                                  for c, r, sim in zip(clips, result.clips, result.simulated)]
            clip_rows = results[str(rise)]
            failed = [c for c in clip_rows if not c["accepted"]]
            rows.append([f"{rise:g}", f"{sum(c['accepted'] for c in clip_rows)}/{len(clip_rows)}",
                         " ".join(str(c["simulated_frames"]) for c in clip_rows),
                         f"{np.median([c['peak_com_acceleration'] for c in clip_rows]):.1f}",
                         " ".join(f"{c['trail_m']:.2f}" for c in failed) or "-",
                         " ".join(f"{c['pelvis_height_m']:.2f}" for c in failed) or "-"])
    finally:
        gait.RISE_S["run"] = default_rise
    _report.print_table(["rise s", "accepted", "frames simulated per clip", "median peak CoM accel m/s^2",
                         "failed: pelvis behind m", "failed: pelvis height m"], rows)
    _report.write_result(args.name, {"checkpoint": args.checkpoint, "seed": args.seed, "indices": indices,
                                     "start_frame": args.start_frame,
                                     "by_rise": results, "environment": _report.environment("cpu")})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
