"""The contact-slip reward term: how fast the simulated feet slide where they touch the floor (one thread per world).

For each of the four foot/toe shapes (``BodyShapes.foot``) of a world, its lowest point p (the geometry of
:mod:`morph_warp.kernels.shape_height`) *touches* when its height is at most ``floor + eps``. The slip of a
touching shape is the horizontal speed of the material point of its body at p:
v_p = v_com + w x (p - c), with v_com, w the body's centre-of-mass and angular velocity (Newton's ``body_qd``)
and c its world centre of mass. The term is

    slip = exp(-k_slip * mean over touching shapes of |v_p.xy|)        (m/s; 1.0 when no shape touches)

written into column ``column`` of the env's (N, K) term array; a world with a non-finite foot state gets 0.
A foot rolling over its edge has v_p ~ 0 there and costs nothing; a flat foot dragged along the floor does.

The gate (which shapes count) is ``GATE_CONTACT`` (above: the simulated shape touches) or ``GATE_REFERENCE``: the
shape counts where the *reference* stands on it at the world's current frame (``stance[frame, k]``, from
:func:`reference_foot_stance`), wherever the simulated foot is. The contact gate pays a policy that lifts its feet
(a foot off the floor never slips); the reference gate asks the foot to be still where the reference plants it.
Layout as in :mod:`morph_warp.kernels.imitation`: body_q (N*B,) wp.transform, body_qd (N*B,) wp.spatial_vector,
body_com (N*B,) wp.vec3 (body frame), world Z-up metres.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from morph_warp.kernels.shape_height import WarpShapes, posed_shape_lowest_point
from morph_warp.motion import quat
from morph_warp.motion.body_shapes import BodyShapes
from morph_warp.motion.surface import LOWEST_POINT_BAND_M, shape_lowest_points

TERM = "slip"
CONTACT_EPS_M = 0.005
GATE_CONTACT = wp.constant(0)
GATE_REFERENCE = wp.constant(1)
GATES = {"contact": GATE_CONTACT, "reference": GATE_REFERENCE}
STANCE_HEIGHT_M = 0.02


@wp.kernel
def contact_slip_kernel(
    body_q: wp.array[wp.transform],
    body_qd: wp.array[wp.spatial_vector],
    body_com: wp.array[wp.vec3],
    body_count: int,
    shape_body: wp.array[wp.int32],
    shape_x: wp.array[wp.transform],
    shape_extents: wp.array[wp.vec3],
    shape_radius: wp.array[wp.float32],
    foot: wp.array[wp.int32],
    band: float,
    floor: float,
    eps: float,
    k_slip: float,
    column: int,
    gate: int,
    stance: wp.array2d[wp.int32],
    frame: wp.array[wp.int32],
    # outputs
    terms: wp.array2d[float],
):
    w = wp.tid()
    total = float(0.0)
    count = int(0)
    finite = int(1)
    for k in range(foot.shape[0]):
        s = foot[k]
        i = w * body_count + shape_body[s]
        X = body_q[i]
        p = posed_shape_lowest_point(X, shape_x[s], shape_extents[s], shape_radius[s], band)
        qd = body_qd[i]
        if not (wp.isfinite(p) and wp.isfinite(wp.spatial_top(qd)) and wp.isfinite(wp.spatial_bottom(qd))):
            finite = 0
        elif (gate == GATE_CONTACT and p[2] - floor <= eps) or (gate == GATE_REFERENCE and stance[frame[w], k] != 0):
            c = wp.transform_point(X, body_com[i])
            v = wp.spatial_top(qd) + wp.cross(wp.spatial_bottom(qd), p - c)
            total += wp.sqrt(v[0] * v[0] + v[1] * v[1])
            count += 1
    value = float(1.0)
    if count > 0:
        value = wp.exp(-k_slip * total / float(count))
    if finite == 0:
        value = 0.0
    terms[w, column] = value


def launch_contact_slip(body_q, body_qd, body_com, body_count: int, shapes: WarpShapes, floor: float, k_slip: float,
                        terms, column: int, eps: float = CONTACT_EPS_M, band: float = LOWEST_POINT_BAND_M, device=None,
                        gate: int = GATE_CONTACT, stance=None, frame=None):
    """Write the slip term of all N worlds into ``terms[:, column]`` ((N, K) float32, K > column).

    ``gate`` ``GATE_REFERENCE`` reads ``stance`` ((F, 4) int32 Warp array, :func:`reference_foot_stance`) at
    ``frame`` ((N,) int32 Warp array, each world's frame index into it). The contact gate reads neither; left out,
    they are allocated here (not in a captured graph: the env passes its own)."""
    n = terms.shape[0]
    if gate not in (GATE_CONTACT, GATE_REFERENCE):
        raise ValueError(f"gate must be {GATE_CONTACT} (contact) or {GATE_REFERENCE} (reference), got {gate}")
    if gate == GATE_REFERENCE and (stance is None or frame is None):
        raise ValueError("the reference gate needs stance and frame")
    if stance is None:
        stance = wp.zeros((1, int(shapes.foot.shape[0])), dtype=wp.int32, device=device or body_q.device)
    if frame is None:
        frame = wp.zeros(n, dtype=wp.int32, device=device or body_q.device)
    if stance.ndim != 2 or stance.shape[1] != shapes.foot.shape[0] or frame.shape != (n,):
        raise ValueError(f"stance must be (F, {shapes.foot.shape[0]}) and frame ({n},), got {stance.shape}, {frame.shape}")
    if body_q.shape != (n * body_count,) or body_qd.shape != body_q.shape or body_com.shape != body_q.shape:
        raise ValueError(f"body arrays must be ({n * body_count},) for {n} worlds of {body_count} bodies, got "
                         f"{body_q.shape}, {body_qd.shape}, {body_com.shape}")
    if not 0 <= column < terms.shape[1]:
        raise ValueError(f"column {column} is outside the {terms.shape[1]} term columns")
    if shapes.body_count_min > body_count:
        raise ValueError(f"the shape table needs {shapes.body_count_min} bodies per world, the worlds have {body_count}")
    wp.launch(
        contact_slip_kernel,
        dim=n,
        inputs=[body_q, body_qd, body_com, int(body_count), shapes.body, shapes.local, shapes.extents, shapes.radius,
                shapes.foot, float(band), float(floor), float(eps), float(k_slip), int(column), int(gate), stance, frame],
        outputs=[terms],
        device=device,
    )


def contact_slip_numpy(body_q, body_qd, body_com, body_count: int, shapes: BodyShapes, floor: float, k_slip: float,
                       eps: float = CONTACT_EPS_M, band: float = LOWEST_POINT_BAND_M, stance=None):
    """numpy twin of ``contact_slip_kernel`` -> (N,) slip term; arrays flat as the kernel reads them
    (body_q (N*B, 7), body_qd (N*B, 6), body_com (N*B, 3)); ``stance`` (N, 4) bool: the reference gate's shapes
    of each world at its frame (None: the contact gate)."""
    B = body_count
    X = np.asarray(body_q, np.float64).reshape(-1, B, 7)
    qd = np.asarray(body_qd, np.float64).reshape(-1, B, 6)
    com = np.asarray(body_com, np.float64).reshape(-1, B, 3)
    foot = np.asarray(shapes.foot)
    bodies = np.asarray(shapes.body)[foot]
    with np.errstate(invalid="ignore", over="ignore"):
        p = shape_lowest_points(shapes, X, band)[:, foot]                          # (N, 4, 3)
        rot = X[:, bodies, 3:] / np.linalg.norm(X[:, bodies, 3:], axis=-1, keepdims=True)
        c = X[:, bodies, :3] + quat.rotate(rot, com[:, bodies])
        v = qd[:, bodies, :3] + np.cross(qd[:, bodies, 3:], p - c)
        speed = np.linalg.norm(v[..., :2], axis=-1)
        touching = p[..., 2] - floor <= eps if stance is None else np.asarray(stance, bool)
        count = touching.sum(-1)
        mean = np.where(count > 0, np.where(touching, speed, 0.0).sum(-1) / np.maximum(count, 1), 0.0)
    value = np.where(count > 0, np.exp(-k_slip * mean), 1.0)
    finite = np.isfinite(p).all((-1, -2)) & np.isfinite(qd[:, bodies]).all((-1, -2))
    return np.where(finite, value, 0.0)


def reference_foot_stance(foot_heights: np.ndarray, height_m: float = STANCE_HEIGHT_M) -> np.ndarray:
    """(F, 4) int32: 1 where the reference stands on foot shape k (``BodyShapes.foot`` order) at frame f, i.e. the
    shape's lowest point is at most ``height_m`` above the floor z = 0; the reference gate's table.

    ``foot_heights`` (F, 4): those lowest points' heights (metres) in the reference as imitated, after grounding
    (``sim.env.foot_heights``, the Warp shape-height kernel)."""
    if not height_m > 0:
        raise ValueError(f"the stance height must be > 0, got {height_m}")
    h = np.asarray(foot_heights)
    if h.ndim != 2 or h.shape[1] != 4:
        raise ValueError(f"foot_heights must be (F, 4), got {h.shape}")
    return (h <= height_m).astype(np.int32)
