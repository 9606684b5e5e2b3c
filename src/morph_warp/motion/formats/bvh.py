"""BVH (Biovision hierarchy) export and import on the SMPL skeleton.

Files are Y-up, centimetres, as Blender and Maya expect: our Z-up metres convert with
``frames.zup_to_yup`` and a factor of 100, and every local rotation q (including the root's) with
q_yup = R^-1 * q * R, R = ``frames.YUP_TO_ZUP_QUAT`` (this keeps FK the same in both frames).

Written layout: the root (pelvis) has 6 channels, ``Xposition Yposition Zposition`` (the pelvis's
absolute position; its OFFSET is the rest pelvis position) then three rotation channels; other
joints have three rotation channels. The rotation channels follow the chosen Euler order, e.g.
``Zrotation Xrotation Yrotation`` for "ZXY": the joint's local rotation is Rz * Rx * Ry (intrinsic,
angles in degrees). Leaf joints (feet, head, hands) end in an ``End Site`` half their own bone long.

The reader accepts any Euler order per joint and SMPL joint names (``left_hip`` or ``L_Hip`` style),
22 or 24 joints, in any file order; it assumes Y-up centimetres with the root's position channels
absolute (the usual convention) and rejects position channels on other joints.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from morph_warp.errors import InputError
from morph_warp.motion import quat
from morph_warp.motion.formats._common import atomic_write, check_fps, make_motion, source_dict
from morph_warp.motion.frames import YUP_TO_ZUP_QUAT, yup_to_zup, zup_to_yup
from morph_warp.motion.kinematics import forward_kinematics, inverse_kinematics
from morph_warp.motion.motion import Motion
from morph_warp.motion.skeleton import Skeleton, smpl_skeleton

CM_PER_M = 100.0
DEFAULT_ORDER = "ZXY"
_AXES = {"X": 0, "Y": 1, "Z": 2}


def _check_order(order: str) -> tuple[int, int, int]:
    order = str(order).upper()
    if len(order) != 3 or sorted(order) != ["X", "Y", "Z"]:
        raise ValueError(f"Euler order must be a permutation of 'XYZ', got {order!r}")
    return tuple(_AXES[a] for a in order)


def _axis_quat(axis: int, angle: np.ndarray) -> np.ndarray:
    q = np.zeros(np.shape(angle) + (4,))
    q[..., axis] = np.sin(0.5 * angle)
    q[..., 3] = np.cos(0.5 * angle)
    return q


def euler_to_quat(angles: np.ndarray, order: str) -> np.ndarray:
    """Intrinsic Euler angles (..., 3) in radians, listed in ``order`` (e.g. "ZXY": angles about Z,
    X, Y; rotation Rz * Rx * Ry) -> unit quaternions (..., 4) (x, y, z, w)."""
    axes = _check_order(order)
    angles = np.asarray(angles, dtype=np.float64)
    q = _axis_quat(axes[0], angles[..., 0])
    for n in (1, 2):
        q = quat.multiply(q, _axis_quat(axes[n], angles[..., n]))
    return q


def quat_to_euler(q: np.ndarray, order: str) -> np.ndarray:
    """Unit quaternions (..., 4) -> intrinsic Euler angles (..., 3) in radians, listed in ``order``.

    The middle angle lies in [-pi/2, pi/2]; at gimbal lock (middle angle +-pi/2) the last angle is 0.
    """
    i, j, k = _check_order(order)
    m = quat.to_matrix(q)
    even = (j - i) % 3 == 1  # XYZ, YZX, ZXY
    s = 1.0 if even else -1.0
    sin_b = np.clip(s * m[..., i, k], -1.0, 1.0)
    beta = np.arcsin(sin_b)
    alpha = np.arctan2(-s * m[..., j, k], m[..., k, k])
    gamma = np.arctan2(-s * m[..., i, j], m[..., i, i])
    locked = np.abs(sin_b) > 1.0 - 1e-10
    if np.any(locked):
        # gamma = 0: the remaining rotation m * Rb(beta)^-1 is about axis i alone
        rb = quat.to_matrix(_axis_quat(j, beta[locked]))
        rest = np.einsum("nab,ncb->nac", m[locked], rb)
        j2, k2 = (i + 1) % 3, (i + 2) % 3
        alpha[locked] = np.arctan2(rest[:, k2, j2], rest[:, j2, j2])
        gamma[locked] = 0.0
    return np.stack([alpha, beta, gamma], axis=-1)


def _to_yup_rotations(q: np.ndarray) -> np.ndarray:
    r = YUP_TO_ZUP_QUAT
    return quat.multiply(quat.multiply(quat.conjugate(r), q), r)


def _to_zup_rotations(q: np.ndarray) -> np.ndarray:
    r = YUP_TO_ZUP_QUAT
    return quat.multiply(quat.multiply(r, q), quat.conjugate(r))


def write(path, motions: list[Motion], order: str = DEFAULT_ORDER) -> Path:
    """Write one Motion as BVH (Y-up, centimetres, degrees) on its skeleton.

    Rotations come from ``motion.rotations`` (on ``motion.skeleton``) or, when absent, from
    ``inverse_kinematics`` of its joints onto the SMPL neutral skeleton (24 joints).

    Args:
        path: destination ``.bvh`` (written atomically).
        motions: exactly one Motion.
        order: Euler order of the rotation channels, a permutation of "XYZ" (default "ZXY").

    Returns:
        The written path.
    """
    if len(motions) != 1:
        raise InputError(path, f"a BVH file holds one clip, got {len(motions)}")
    axes = _check_order(order)
    m = motions[0]
    if m.rotations is not None:
        rotations, root, sk = m.rotations, m.root_translation, m.skeleton
    else:
        sk = smpl_skeleton()
        ik = inverse_kinematics(m.joints, sk)
        rotations, root = ik.rotations, ik.root_translation
    euler = np.degrees(quat_to_euler(_to_yup_rotations(np.asarray(rotations, np.float64)), order))
    offsets = zup_to_yup(sk.offsets) * CM_PER_M
    root_cm = zup_to_yup(np.asarray(root, np.float64)) * CM_PER_M
    rot_channels = " ".join("XYZ"[a] + "rotation" for a in axes)

    lines = ["HIERARCHY"]

    def emit(j: int, depth: int):
        pad = "\t" * depth
        kind = "ROOT" if sk.parents[j] < 0 else "JOINT"
        lines.append(f"{pad}{kind} {sk.names[j]}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}\tOFFSET {_fmt(offsets[j])}")
        if sk.parents[j] < 0:
            lines.append(f"{pad}\tCHANNELS 6 Xposition Yposition Zposition {rot_channels}")
        else:
            lines.append(f"{pad}\tCHANNELS 3 {rot_channels}")
        kids = sk.children(j)
        for c in kids:
            emit(c, depth + 1)
        if not kids:
            lines.append(f"{pad}\tEnd Site")
            lines.append(f"{pad}\t{{")
            lines.append(f"{pad}\t\tOFFSET {_fmt(0.5 * offsets[j])}")
            lines.append(f"{pad}\t}}")
        lines.append(f"{pad}}}")

    order_dfs: list[int] = []

    def dfs(j: int):
        order_dfs.append(j)
        for c in sk.children(j):
            dfs(c)

    root_joint = int(np.nonzero(sk.parents < 0)[0][0])
    emit(root_joint, 0)
    dfs(root_joint)
    lines.append("MOTION")
    lines.append(f"Frames: {m.frame_count}")
    lines.append(f"Frame Time: {1.0 / m.fps:.10g}")
    values = np.concatenate([root_cm[:, None, :], euler[:, order_dfs]], axis=1).reshape(m.frame_count, -1)
    for row in values:
        lines.append(" ".join(f"{v:.6f}" for v in row))
    text = "\n".join(lines) + "\n"
    return atomic_write(path, lambda fh: fh.write(text.encode("ascii")))


def _fmt(v) -> str:
    return " ".join(f"{x:.6f}" for x in v)


# ---------------------------------------------------------------------------------------------- reader


def _canonical(name: str) -> str:
    n = name.strip().lower()
    n = re.sub(r"^l_", "left_", n)
    n = re.sub(r"^r_", "right_", n)
    return n


class _Joint:
    def __init__(self, name: str, parent: int):
        self.name = name
        self.parent = parent
        self.offset = np.zeros(3)
        self.channels: list[str] = []


def _parse_hierarchy(path, tokens: list[str]) -> tuple[list[_Joint], int]:
    """Joints in file order and the index of the token after the hierarchy."""
    joints: list[_Joint] = []
    pos = 0

    def take() -> str:
        nonlocal pos
        if pos >= len(tokens):
            raise InputError(path, "BVH hierarchy ends unexpectedly")
        pos += 1
        return tokens[pos - 1]

    def expect(word: str):
        got = take()
        if got != word:
            raise InputError(path, f"BVH: expected '{word}', got '{got}'")

    def numbers(n: int) -> list[float]:
        try:
            values = [float(take()) for _ in range(n)]
        except ValueError:
            raise InputError(path, "BVH: a number was expected in the hierarchy") from None
        if not all(np.isfinite(values)):
            raise InputError(path, "BVH: the hierarchy holds a NaN or infinite number")
        return values

    def joint(parent: int):
        name = take()
        j = _Joint(name, parent)
        joints.append(j)
        me = len(joints) - 1
        expect("{")
        while True:
            word = take()
            if word == "OFFSET":
                j.offset = np.array(numbers(3))
            elif word == "CHANNELS":
                try:
                    n = int(take())
                except ValueError:
                    raise InputError(path, f"BVH: bad channel count for joint '{name}'") from None
                j.channels = [take() for _ in range(n)]
            elif word == "JOINT":
                joint(me)
            elif word == "End":
                expect("Site")
                expect("{")
                expect("OFFSET")
                numbers(3)
                expect("}")
            elif word == "}":
                return
            else:
                raise InputError(path, f"BVH: unexpected '{word}' in joint '{name}'")

    expect("HIERARCHY")
    expect("ROOT")
    joint(-1)
    return joints, pos


def _read_text(path) -> str:
    try:
        return Path(path).read_text(encoding="ascii", errors="strict")
    except UnicodeDecodeError:
        raise InputError(path, "not a text BVH file") from None
    except OSError as err:
        raise InputError(path, f"unreadable file ({err.strerror or err})") from None


def read(path, fps: float | None = None) -> list[Motion]:
    """Read a BVH file on the SMPL skeleton.

    Args:
        path: the ``.bvh`` (Y-up, centimetres, degrees).
        fps: overrides ``Frame Time``.

    Returns:
        One Motion: rotations (T, K, 4) local, root_translation (T, 3), joints (T, K, 3) by FK,
        Z-up metres, on a Skeleton in SMPL order built from the file's offsets (K = 22 or 24).
    """
    text = _read_text(path)
    split = re.search(r"^\s*MOTION\s*$", text, re.M)
    if split is None:
        raise InputError(path, "BVH file has no MOTION section")
    head, body = text[: split.start()], text[split.end() :]
    joints, _ = _parse_hierarchy(path, head.split())
    frames, frame_time, values = _parse_motion(path, body)
    rate = check_fps(path, _fps_from_frame_time(path, frame_time) if fps is None else fps)

    smpl = smpl_skeleton()
    index = {n: i for i, n in enumerate(smpl.names)}
    order = []
    for j in joints:
        c = _canonical(j.name)
        if c not in index:
            raise InputError(path, f"BVH joint '{j.name}' is not an SMPL joint")
        order.append(index[c])
    k = len(joints)
    if sorted(order) != list(range(k)) or k not in (22, 24):
        raise InputError(path, f"BVH joints must be the first 22 or all 24 SMPL joints, got {k}")
    for j, si in zip(joints, order):
        want = smpl.parents[si]
        got = -1 if j.parent < 0 else order[j.parent]
        if want != got:
            raise InputError(path, f"BVH joint '{j.name}' has the wrong parent for the SMPL hierarchy")

    width = sum(len(j.channels) for j in joints)
    if values.size != frames * width:
        raise InputError(path, f"BVH motion has {values.size} values, expected {frames} frames x {width} channels")
    values = values.reshape(frames, width)

    rot_yup = np.zeros((frames, k, 4))
    rot_yup[..., 3] = 1.0
    root_yup = np.broadcast_to(joints[0].offset, (frames, 3)).copy()
    col = 0
    for fi, j in enumerate(joints):
        q = quat.identity((frames,))
        for ch in j.channels:
            axis = _AXES.get(ch[:1].upper()) if len(ch) > 1 else None
            kind = ch[1:].lower()
            if axis is None or kind not in ("rotation", "position"):
                raise InputError(path, f"BVH: unknown channel '{ch}' on joint '{j.name}'")
            if kind == "rotation":
                q = quat.multiply(q, _axis_quat(axis, np.radians(values[:, col])))
            elif j.parent >= 0:
                raise InputError(path, f"BVH: position channels on non-root joint '{j.name}' are not supported")
            else:
                root_yup[:, axis] = values[:, col]
            col += 1
        rot_yup[:, order[fi]] = q

    offsets = np.zeros((k, 3))
    for j, si in zip(joints, order):
        offsets[si] = yup_to_zup(j.offset) / CM_PER_M
    offsets.setflags(write=False)
    parents = smpl.parents[:k].copy()
    parents.setflags(write=False)
    sk = Skeleton(smpl.names[:k], parents, offsets)
    rotations = quat.normalize(_to_zup_rotations(rot_yup))
    root = yup_to_zup(root_yup) / CM_PER_M
    _, positions = forward_kinematics(rotations, root, sk)
    return [
        make_motion(
            path,
            joints=positions,
            fps=rate,
            rotations=rotations,
            root_translation=root,
            skeleton=sk,
            name=Path(path).stem,
            source=source_dict(path, "bvh", rate, frame_time=frame_time, joint_names=[j.name for j in joints]),
        )
    ]


def _parse_motion(path, body: str) -> tuple[int, float, np.ndarray]:
    m = re.match(r"\s*Frames:\s*(\S+)\s+Frame\s+Time:\s*(\S+)", body)
    if not m:
        raise InputError(path, "BVH MOTION section lacks 'Frames:' and 'Frame Time:'")
    try:
        frames = int(m.group(1))
        frame_time = float(m.group(2))
    except ValueError:
        raise InputError(path, "BVH 'Frames:' or 'Frame Time:' is not a number") from None
    if frames < 1:
        raise InputError(path, "BVH motion has zero frames")
    try:
        values = np.array(body[m.end() :].split(), dtype=np.float64)
    except ValueError:
        raise InputError(path, "BVH motion data holds a value that is not a number") from None
    if not np.all(np.isfinite(values)):
        raise InputError(path, "BVH motion data contains NaN or Inf values")
    return frames, frame_time, values


def _fps_from_frame_time(path, frame_time: float) -> float:
    if not np.isfinite(frame_time) or frame_time <= 0:
        raise InputError(path, f"BVH 'Frame Time' must be positive, got {frame_time}")
    fps = 1.0 / frame_time
    nearest = round(fps)
    return float(nearest) if nearest > 0 and abs(fps - nearest) < 1e-4 * nearest else fps
