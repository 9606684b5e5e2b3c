"""The SMPL rig as the procedural generator sees it: joint indices, per-axis joint angles, limits.

Poses are written as **per-axis joint angles** ``(T, 24, 3)`` radians: for every joint the angles
about its body's x, y and z axes (rest frame: x the character's left, y backwards, z up; the
character faces -Y). A joint's local rotation composes them in that joint's hinge order
(``morph_warp.motion.joint_limits.HINGE_ORDER``: x, y, z for most joints, z, x, y for the shoulders),
``R = R_i(a_i) R_j(a_j) R_k(a_k)`` — exactly the simulated humanoid's hinge chain — so clamping each
angle to ``joint_ranges`` keeps every generated pose inside the humanoid's joint limits.

Generators write **left-semantic** angles for both sides: a right-side joint gets the angles its
left counterpart would have for the mirrored pose, and :data:`SIDE_SIGN` (x kept, y and z negated on
the right, the reflection x -> -x) turns them into the actual angles. Sign conventions (left side
and midline): hip flexion -x, hip abduction -y; knee flexion +x; ankle dorsiflexion -x; spine flexion
(forward bend) +x, spine twist +z turns the chest to the left; shoulder with the arm hanging: +y
lowers the arm from the T-pose, -y raises it, -x swings a hanging arm forwards, -z swings it
forwards horizontally; elbow flexion -z.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from morph_warp.motion import quat
from morph_warp.motion.body_shapes import BOX, smpl_body_shapes
from morph_warp.motion.skeleton import smpl_skeleton
from morph_warp.motion.joint_limits import HINGE_ORDER, joint_ranges
from morph_warp.motion.joint_coords import euler_to_quat, quat_to_euler

JOINTS = 24
PELVIS, SPINE1, SPINE2, SPINE3, NECK, HEAD = 0, 3, 6, 9, 12, 15
# (left, right) pairs
HIP, KNEE, ANKLE, TOE = (1, 2), (4, 5), (7, 8), (10, 11)
COLLAR, SHOULDER, ELBOW, WRIST, HAND = (13, 14), (16, 17), (18, 19), (20, 21), (22, 23)
LEG_IK_JOINTS = HIP + KNEE + ANKLE

# the hinge composition order of every joint (row 0, the free root, composes x, y, z)
ORDERS = np.array([(0, 1, 2)] + [HINGE_ORDER[n] for n in smpl_skeleton().names[1:]], dtype=np.int64)


def _side_sign() -> np.ndarray:
    sign = np.ones((JOINTS, 3))
    for j, name in enumerate(smpl_skeleton().names):
        if name.startswith("right_"):
            sign[j, 1:] = -1.0
    return sign


SIDE_SIGN = _side_sign()
"""(24, 3) multiplier from left-semantic to actual per-axis angles (right joints: y, z negated)."""


def _limits() -> np.ndarray:
    lim = np.zeros((JOINTS, 3, 2))
    for j, name in enumerate(smpl_skeleton().names[1:], start=1):
        lim[j] = joint_ranges(name)
    return lim


LIMITS = _limits()
"""(24, 3, 2) lower/upper limit of each joint's angle about its x, y, z axis, radians (root: 0)."""


def clamp_angles(angles: np.ndarray) -> np.ndarray:
    """Actual per-axis angles (T, 24, 3) radians clipped to :data:`LIMITS` (the root row is kept)."""
    out = np.clip(angles, LIMITS[:, :, 0], LIMITS[:, :, 1])
    out[:, 0] = angles[:, 0]
    return out


def angles_to_rotations(angles: np.ndarray, joints=None) -> np.ndarray:
    """Local rotations from actual per-axis angles.

    Args:
        angles: (T, K, 3) radians about each joint's x, y, z axes.
        joints: the K joint indices (default: all 24).

    Returns:
        (T, K, 4) float64 quaternions (x, y, z, w), each joint's angles composed in its hinge order.
    """
    joints = np.arange(JOINTS) if joints is None else np.asarray(joints)
    out = np.empty(angles.shape[:-1] + (4,))
    orders = ORDERS[joints]
    for order in {tuple(o) for o in orders.tolist()}:
        sel = np.all(orders == order, axis=-1)
        out[:, sel] = euler_to_quat(angles[:, sel][..., list(order)], order)
    return out


def rotations_to_angles(rotations: np.ndarray, joints) -> np.ndarray:
    """Actual per-axis angles (T, K, 3) radians of local rotations (T, K, 4) of the given joints
    (inverse of :func:`angles_to_rotations`; the middle hinge angle lies in [-pi/2, pi/2])."""
    joints = np.asarray(joints)
    out = np.empty(rotations.shape[:-1] + (3,))
    orders = ORDERS[joints]
    for order in {tuple(o) for o in orders.tolist()}:
        sel = np.all(orders == order, axis=-1)
        e = quat_to_euler(rotations[:, sel], order)  # angles in hinge order
        per_axis = np.empty_like(e)
        per_axis[..., list(order)] = e
        out[:, sel] = per_axis
    return out


def axis_rotation(axis: int, angle: np.ndarray) -> np.ndarray:
    """Rotations (..., 4) by ``angle`` (...) radians about the x (0), y (1) or z (2) axis."""
    angle = np.asarray(angle, dtype=np.float64)
    q = np.zeros(angle.shape + (4,))
    q[..., axis] = np.sin(0.5 * angle)
    q[..., 3] = np.cos(0.5 * angle)
    return q


def heading_rotation(yaw: np.ndarray) -> np.ndarray:
    """Rotations (..., 4) about the vertical by ``yaw`` (...) radians (0: facing -Y)."""
    return axis_rotation(2, yaw)


def forward_vector(yaw: np.ndarray) -> np.ndarray:
    """(..., 2) horizontal unit facing direction for heading ``yaw`` radians: (sin yaw, -cos yaw)."""
    yaw = np.asarray(yaw, dtype=np.float64)
    return np.stack([np.sin(yaw), -np.cos(yaw)], axis=-1)


def left_vector(yaw: np.ndarray) -> np.ndarray:
    """(..., 2) horizontal unit vector to the character's left for heading ``yaw``: (cos yaw, sin yaw)."""
    yaw = np.asarray(yaw, dtype=np.float64)
    return np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)


def to_world_xy(yaw: np.ndarray, local_xy: np.ndarray) -> np.ndarray:
    """Horizontal vectors (..., 2) given in the character's heading frame (x left, y back) -> world."""
    c, s = np.cos(yaw), np.sin(yaw)
    x, y = local_xy[..., 0], local_xy[..., 1]
    return np.stack([c * x - s * y, s * x + c * y], axis=-1)


class Rig:
    """Numbers of the SMPL skeleton the generator needs, computed once (see :func:`rig`).

    Attributes:
        skeleton: the SMPL neutral skeleton (Z-up metres).
        offsets: (24, 3) float64 rest offsets from the parent joint, metres.
        ankle_height: (2,) height of the left/right ankle joint above its foot's sole when the foot
            is flat, metres (the sole is the bottom of the foot boxes of ``smpl_body_shapes``).
        standing_height: root (pelvis) height, metres, that puts the rest pose's soles on z = 0.
        ankle_from_ball: (2, 3) the ankle joint relative to the ball of its foot (the sole point
            below the toe-base joint, the foot's reference point) in the foot's frame, metres.
        foot_offset: (2, 2) horizontal rest position of each foot's ball relative to the pelvis, in
            the heading frame (x left, y back), metres.
        leg_reach: (2,) the longest hip-to-ankle distance the generator asks of each leg (98.5% of
            full extension, so the knee stays off its singular straight pose), metres.
        shoulder: (2, 3) rest position of each shoulder joint in the spine3 frame, metres.
        neutral_wrist: (2, 3) wrist position in the spine3 frame in the neutral standing pose.
        neutral_elbow_dir: (2, 3) unit direction in which the neutral elbow points, spine3 frame.
    """

    def __init__(self):
        sk = smpl_skeleton()
        self.skeleton = sk
        self.offsets = np.asarray(sk.offsets, dtype=np.float64)
        rest = sk.rest_positions() - sk.rest_positions()[0]
        shapes = smpl_body_shapes(sk)
        heights = []
        for a in ANKLE:
            if shapes.kind[a] != BOX:
                raise ValueError("the ankle shape must be a box")
            heights.append(-(shapes.pos[a, 2] - shapes.size[a, 2]))
        self.ankle_height = np.array(heights)
        self.standing_height = float(-(rest[ANKLE[0], 2] - self.ankle_height[0]))
        # the ball of each foot: the sole point below the toe-base joint
        self.ankle_from_ball = np.stack(
            [np.array([-self.offsets[t, 0], -self.offsets[t, 1], h]) for t, h in zip(TOE, self.ankle_height)]
        )
        self.foot_offset = np.stack([rest[a, :2] + self.offsets[t, :2] for a, t in zip(ANKLE, TOE)])
        self.leg_reach = np.array([0.985 * self._leg_length(s) for s in (0, 1)])
        self.shoulder = np.stack(
            [self.offsets[c] + self.offsets[s] for c, s in zip(COLLAR, SHOULDER)]
        )
        self.neutral_wrist, self.neutral_elbow_dir = self._neutral_arm()

    def _leg_length(self, side: int) -> float:
        a = self.offsets[KNEE[side]]
        b = self.offsets[ANKLE[side]]
        # longest |a + Rx(theta) b| over theta (the knee hinge is the x axis)
        k1 = a[1] * b[1] + a[2] * b[2]
        k2 = a[2] * b[1] - a[1] * b[2]
        return float(np.sqrt(a @ a + b @ b + 2.0 * (a[0] * b[0] + np.hypot(k1, k2))))

    def _neutral_arm(self) -> tuple[np.ndarray, np.ndarray]:
        ang = clamp_angles(NEUTRAL[None] * SIDE_SIGN)
        wrists, dirs = [], []
        for side in (0, 1):
            c, s, e, w = COLLAR[side], SHOULDER[side], ELBOW[side], WRIST[side]
            r = angles_to_rotations(ang[:, [c, s, e]], [c, s, e])[0]
            g_c = r[0]
            g_s = quat.multiply(g_c, r[1])
            g_e = quat.multiply(g_s, r[2])
            p_s = self.offsets[c] + quat.rotate(g_c, self.offsets[s])
            p_e = p_s + quat.rotate(g_s, self.offsets[e])
            p_w = p_e + quat.rotate(g_e, self.offsets[w])
            line = (p_w - p_s) / np.linalg.norm(p_w - p_s)
            out = (p_e - p_s) - ((p_e - p_s) @ line) * line
            wrists.append(p_w)
            dirs.append(out / np.linalg.norm(out))
        return np.stack(wrists), np.stack(dirs)


def _neutral() -> np.ndarray:
    """(24, 3) left-semantic per-axis angles of the relaxed standing pose (arms hanging)."""
    a = np.zeros((JOINTS, 3))
    for s in SHOULDER:
        a[s] = (0.0, 1.32, -0.08)  # arm lowered ~75 degrees from the T-pose, slightly forwards
    for e in ELBOW:
        a[e] = (0.0, 0.0, -0.25)  # elbows a little flexed
    for w in WRIST:
        a[w] = (0.0, 0.1, 0.0)
    a[SPINE1] = (0.02, 0.0, 0.0)
    a[NECK] = (-0.02, 0.0, 0.0)
    return a


NEUTRAL = _neutral()
"""(24, 3) left-semantic per-axis angles (radians) of the relaxed standing pose."""


@lru_cache(maxsize=1)
def rig() -> Rig:
    """The shared :class:`Rig` of the SMPL neutral skeleton."""
    return Rig()
