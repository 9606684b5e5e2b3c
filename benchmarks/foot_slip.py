"""How far the simulated feet slide while they stand flat on the floor (mm per frame), policy against zero actions.

Each clip is simulated from frame 0 (as refine does), with the policy's mean action or with zero actions, and the
motion of its flat-standing foot boxes is measured.

    python benchmarks/foot_slip.py --checkpoint RUNS/walks8/checkpoint.pt --motions WALKS/clips --device cpu
    python benchmarks/foot_slip.py --checkpoint RUNS/walks8/checkpoint.pt --motions WALKS/clips --zero-actions

A foot box (the four foot and toe boxes of the humanoid) *stands* in a transition t -> t+1 of the policy rate when at
least 3 of its 8 corners are at or below the simulated floor (``EnvConfig.floor_height_m``) in both frames: it is
pressed flat into the soft contact. A box *touches* when at least one corner is (flat, or on an edge or corner).
A standing box's *slip* is the horizontal displacement of the centroid of its standing corners (mm per frame), its
*twist* the turn of those corners about their centroid (degrees per frame). Static friction gives
0 for both; the refine metric Skate (``metrics.physical``) counts every foot point within 5 mm of the floor, swing
feet brushing it included, so it cannot tell a dragged foot from a sliding one. As a control, a lone box of the
foot's size is pushed along the same floor with the same solver (:func:`box_push_drift`). Each clip also reports
the mean of the env's contact-slip reward term over its steps (``kernels/contact_slip.py``: exp(-5 x the mean
horizontal speed of the touching foot points); 1 means no slip). Writes
``benchmarks/results/<--name>.json`` and prints a table.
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

CORNER_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
MIN_STANDING_CORNERS = 3


def box_corners(shapes, body_transforms: np.ndarray, boxes) -> np.ndarray:
    """World corners of some box shapes.

    Args:
        shapes: a ``BodyShapes`` table.
        body_transforms: (T, B, 7) body frames (px, py, pz, qx, qy, qz, qw), world Z-up metres.
        boxes: indices of K box shapes in ``shapes``.

    Returns:
        (T, K, 8, 3) float64 corner positions, metres.
    """
    from morph_warp.motion import quat
    from morph_warp.motion.surface import shape_world_poses

    centres, rotations = shape_world_poses(shapes, body_transforms)
    boxes = np.asarray(boxes)
    local = CORNER_SIGNS[None] * np.asarray(shapes.size, dtype=np.float64)[boxes][:, None]  # (K, 8, 3)
    return quat.rotate(rotations[:, boxes, None], local[None]) + centres[:, boxes, None]


def standing_slip(corners: np.ndarray, floor_m: float, min_corners: int = MIN_STANDING_CORNERS) -> tuple[np.ndarray, np.ndarray]:
    """Slip and twist of every standing box transition.

    Args:
        corners: (T, K, 8, 3) box corners, world Z-up metres.
        floor_m: height of the floor, metres.
        min_corners: corners at or below the floor in both frames for a box to count as standing.

    Returns:
        slip: (n,) metres per frame, the centroid displacement of the standing corners (floor plane).
        twist: (n,) radians per frame, the turn of those corners about their centroid (absolute).
        n is the number of (transition, box) pairs that stand.
    """
    below = corners[..., 2] <= floor_m
    both = below[:-1] & below[1:]  # (T-1, K, 8)
    slips, twists = [], []
    for t, k in zip(*np.nonzero(both.sum(-1) >= min_corners)):
        m = both[t, k]
        a, b = corners[t, k, m, :2], corners[t + 1, k, m, :2]
        ca, cb = a.mean(0), b.mean(0)
        slips.append(np.linalg.norm(cb - ca))
        da, db = a - ca, b - cb
        twists.append(abs(np.arctan2(np.sum(da[:, 0] * db[:, 1] - da[:, 1] * db[:, 0]), np.sum(da * db))))
    return np.asarray(slips, dtype=np.float64), np.asarray(twists, dtype=np.float64)


def touching_count(corners: np.ndarray, floor_m: float) -> int:
    """(transition, box) pairs with at least one corner at or below the floor in both frames (standing or on an edge)."""
    below = (corners[..., 2] <= floor_m).any(-1)
    return int((below[:-1] & below[1:]).sum())


def summary(slip: np.ndarray, twist: np.ndarray) -> dict:
    """Counts and statistics (mm and degrees per frame) of :func:`standing_slip`'s output; None where there is none."""
    if slip.size == 0:
        return {"standing": 0, "slip_median_mm": None, "slip_mean_mm": None, "slip_p90_mm": None, "twist_median_deg": None}
    return {"standing": int(slip.size), "slip_median_mm": float(1000 * np.median(slip)),
            "slip_mean_mm": float(1000 * slip.mean()), "slip_p90_mm": float(1000 * np.percentile(slip, 90)),
            "twist_median_deg": float(np.degrees(np.median(twist)))}


def box_push_drift(push_fractions, env_config, device: str = "cpu") -> list[dict]:
    """The control: one free box of the left foot's size and friction, resting on the env's floor with the env's
    solver and time step, pushed sideways by a constant force (a fraction of its weight) from 0.5 s on.

    Returns one dict per fraction: ``push_mg`` and ``drift_mm_s``, the box's mean horizontal speed (mm/s) over the
    last second of 2 s. Static friction (mu = 1) holds it below a push of 1 mg, up to the soft contact's creep.
    """
    import newton
    import warp as wp

    from morph_warp.sim.humanoid import DEFAULT_SOLVER_OPTIONS, _shape_cfg, load_humanoid_spec

    spec = load_humanoid_spec()
    foot = int(spec.shapes.foot[0])
    hx, hy, hz = (float(v) for v in spec.shapes.size[foot])
    dt = 1.0 / (env_config.physics_hz * env_config.substeps)
    steps, start = int(round(2.0 / dt)), int(round(0.5 / dt))
    out = []
    for frac in push_fractions:
        builder = newton.ModelBuilder()
        floor = float(env_config.floor_height_m)
        body = builder.add_body(xform=wp.transform(wp.vec3(0.0, 0.0, floor + hz), wp.quat_identity()))
        # the humanoid's own shape settings (density, the three frictions, collision group) for this box
        builder.add_shape_box(body, hx=hx, hy=hy, hz=hz, cfg=_shape_cfg(builder, spec.density[foot], spec.friction[foot]))
        builder.add_ground_plane(height=floor)
        model = builder.finalize(device=device)
        solver = newton.solvers.SolverMuJoCo(model, **{**DEFAULT_SOLVER_OPTIONS, **env_config.solver_options})
        s0, s1, control = model.state(), model.state(), model.control()
        weight = float(model.body_mass.numpy()[0]) * 9.81
        xs = []
        for step in range(steps):
            s0.clear_forces()
            if step >= start:
                s0.body_f.assign(np.array([[frac * weight, 0, 0, 0, 0, 0]], dtype=np.float32))
            solver.step(s0, s1, control, None, dt)
            s0, s1 = s1, s0
            xs.append(s0.body_q.numpy()[0, :2].copy())
        last = int(round(1.0 / dt))
        out.append({"push_mg": float(frac), "drift_mm_s": float(1000 * np.linalg.norm(xs[-1] - xs[-1 - last]))})
    return out


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.2f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    _report.add_rollout_arguments(ap)
    ap.add_argument("--zero-actions", action="store_true", help="simulate with zero actions (PD onto the reference) instead of the policy")
    ap.add_argument("--starts", type=int, default=1,
                    help="simulate each clip also from K-1 later frames, evenly spaced over its first 80%% (default 1: frame 0 only), "
                         "so that policies that fall early still give standing feet to measure")
    ap.add_argument("--name", default="foot_slip", help="results file benchmarks/results/NAME.json")
    args = ap.parse_args()

    from morph_warp.motion.body_shapes import smpl_body_shapes
    from morph_warp.sim.env import ImitationEnv

    def later_starts(motions):
        return [m.frames(int(k * 0.8 * m.frame_count / args.starts), m.frame_count).copy(name=f"{m.name}@{k}")
                for m in motions for k in range(args.starts)]

    zero = None
    if args.zero_actions:
        from survival import zero_action_policy as zero
    policy, reference, sims = _report.simulate_from_args(args, wrap_policy=zero, expand_motions=later_starts if args.starts > 1 else None,
                                                         record=True)
    slip_term = ImitationEnv.term_names.index("slip")
    shapes = smpl_body_shapes()
    floor = float(policy.env_config.floor_height_m)

    rows, clips, all_slip, all_twist = [], {}, [], []
    for name, sim in zip(reference.names, sims):
        corners = box_corners(shapes, sim.body_q, shapes.foot)
        slip, twist = standing_slip(corners, floor)
        all_slip.append(slip)
        all_twist.append(twist)
        s = summary(slip, twist)
        s["touching"] = touching_count(corners, floor)
        s["survived"] = sim.body_q.shape[0] / sim.reference_pos.shape[0]
        s["slip_term_mean"] = float(sim.terms[1:, slip_term].mean()) if sim.terms.shape[0] > 1 else None
        clips[name] = s
        rows.append([name, f"{s['survived']:.2f}", s["touching"], s["standing"], _fmt(s["slip_median_mm"]), _fmt(s["slip_mean_mm"]),
                     _fmt(s["slip_p90_mm"]), _fmt(s["twist_median_deg"]), _fmt(s["slip_term_mean"])])
    total = summary(np.concatenate(all_slip), np.concatenate(all_twist))
    total["touching"] = sum(c["touching"] for c in clips.values())
    total["slip_term_mean"] = float(np.mean([c["slip_term_mean"] for c in clips.values() if c["slip_term_mean"] is not None]))
    rows.append(["all", f"{np.mean([c['survived'] for c in clips.values()]):.2f}", total["touching"], total["standing"],
                 _fmt(total["slip_median_mm"]), _fmt(total["slip_mean_mm"]), _fmt(total["slip_p90_mm"]),
                 _fmt(total["twist_median_deg"]), _fmt(total["slip_term_mean"])])
    _report.print_table(["clip", "survived", "touching box-frames", "standing (>= 3 corners)", "slip median mm/frame", "slip mean", "slip p90",
                         "twist median deg/frame", "slip term (mean)"], rows)
    control = box_push_drift((0.2, 0.5, 0.9), policy.env_config, args.device)
    print("control, a foot box on the floor pushed sideways: " + ", ".join(f"{c['push_mg']} mg -> {c['drift_mm_s']:.1f} mm/s" for c in control))
    payload = {"benchmark": "foot_slip", **_report.environment(args.device),
               "settings": {"checkpoint": Path(args.checkpoint).name, "batch": args.batch, "zero_actions": args.zero_actions,
                            "motions": [Path(p).name for p in args.motions], "starts": args.starts, "floor_m": floor,
                            "min_standing_corners": MIN_STANDING_CORNERS, "control_hz": policy.env_config.control_hz},
               "all": total, "clips": clips, "box_push_control": control}
    print(f"wrote {_report.write_result(args.name, payload)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
