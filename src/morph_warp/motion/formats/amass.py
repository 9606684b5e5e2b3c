"""AMASS-style SMPL parameter files (``.npz``) converted to our skeleton by forward kinematics.

Keys used:
- ``poses``: (T, 72 | 156 | 165) axis-angle (radians) per joint, SMPL (24 joints), SMPL-H (52) or
  SMPL-X (55); the first 22 joints are SMPL's body joints in every case. SMPL's joints 22-23 (hands)
  come from columns 66:72 of a 72-wide array; for SMPL-H/X (whose joint 22 onwards are jaw, eyes,
  fingers) they are left at identity.
- ``trans``: (T, 3) root translation, metres, in AMASS's Z-up world.
- ``mocap_framerate`` (or ``mocap_frame_rate``): frames per second; required unless ``fps=`` is given.
- ``betas``, ``gender``: ignored (the neutral mean-shape skeleton is used); their presence is noted in
  ``source["ignored"]``.

Conversion: SMPL's template is Y-up while its rotations act in AMASS's Z-up world. Our rest skeleton
is SMPL's template rotated by R = +90 degrees about X (``frames.YUP_TO_ZUP_QUAT``), so for non-root
joints q_ours = R * q_smpl * R^-1 and for the root q_root_ours = root_orient * R^-1 (root_orient maps
the Y-up template into the Z-up world). The pelvis sits at trans + J0, where J0 is SMPL's template
pelvis rest position in its Y-up coordinates, added unrotated (SMPL rotates the root about J0).
With every pose zero the template lies along +Y (AMASS clips stand up through their root_orient).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from morph_warp.errors import InputError
from morph_warp.motion import quat
from morph_warp.motion.formats._common import check_array, check_fps, make_motion, source_dict
from morph_warp.motion.formats.ours import open_npz
from morph_warp.motion.frames import YUP_TO_ZUP_QUAT, zup_to_yup
from morph_warp.motion.kinematics import forward_kinematics
from morph_warp.motion.motion import Motion
from morph_warp.motion.skeleton import SMPL_JOINT_COUNT, smpl_skeleton

POSE_WIDTHS = (72, 156, 165)
_FPS_KEYS = ("mocap_framerate", "mocap_frame_rate")
_IGNORED_KEYS = ("betas", "gender", "dmpls")


def smpl_to_ours(poses: np.ndarray, trans: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Local rotations and pelvis positions on our Z-up SMPL skeleton from SMPL parameters.

    Args:
        poses: (T, 72 | 156 | 165) axis-angle, radians (SMPL local rotations; joint 0 = root_orient).
        trans: (T, 3) SMPL root translation, metres, Z-up world.

    Returns:
        rotations (T, 24, 4) float64 local (x, y, z, w) on ``smpl_skeleton()``, and
        root_translation (T, 3) float64 pelvis positions, Z-up metres.
    """
    poses = np.asarray(poses, dtype=np.float64)
    t = poses.shape[0]
    axis_angle = np.zeros((t, SMPL_JOINT_COUNT, 3))
    used = SMPL_JOINT_COUNT if poses.shape[1] == 3 * SMPL_JOINT_COUNT else 22
    axis_angle[:, :used] = poses[:, : 3 * used].reshape(t, used, 3)
    q_smpl = quat.from_axis_angle(axis_angle)
    r = YUP_TO_ZUP_QUAT
    r_inv = quat.conjugate(r)
    rotations = np.empty_like(q_smpl)
    rotations[:, 1:] = quat.multiply(quat.multiply(r, q_smpl[:, 1:]), r_inv)
    rotations[:, 0] = quat.multiply(q_smpl[:, 0], r_inv)
    pelvis_rest_yup = zup_to_yup(smpl_skeleton().offsets[0])
    return quat.normalize(rotations), np.asarray(trans, dtype=np.float64) + pelvis_rest_yup


def read(path, fps: float | None = None) -> list[Motion]:
    """Read an AMASS-style SMPL ``.npz``.

    Args:
        path: the file.
        fps: frame rate; overrides ``mocap_framerate``, required where the file has none.

    Returns:
        One Motion with joints (T, 24, 3) (FK on the neutral skeleton), rotations (T, 24, 4) and
        root_translation (T, 3), Z-up metres; ``name`` the file stem.
    """
    with open_npz(path) as npz:
        keys = set(npz.files)
        for key in ("poses", "trans"):
            if key not in keys:
                raise InputError(path, f"AMASS file has no '{key}' array")
        poses = npz["poses"]
        trans = npz["trans"]
        fps_key = next((k for k in _FPS_KEYS if k in keys), None)
        stored = None if fps_key is None else npz[fps_key]
    if stored is not None:
        if stored.size != 1 or stored.dtype.kind not in "fiu":
            raise InputError(path, f"'{fps_key}' must be one number, got {stored.dtype} {stored.shape}")
        stored = check_fps(path, stored.reshape(()).item())
    if fps is None and stored is None:
        raise InputError(path, "AMASS file has no 'mocap_framerate'; pass the frame rate with fps=")
    rate = check_fps(path, stored if fps is None else fps)
    poses = check_array(path, poses, "poses", (None, POSE_WIDTHS))
    trans = check_array(path, trans, "trans", (poses.shape[0], 3))
    rotations, root = smpl_to_ours(poses, trans)
    _, joints = forward_kinematics(rotations, root, smpl_skeleton())
    ignored = sorted(k for k in _IGNORED_KEYS if k in keys)
    source = source_dict(
        path,
        "amass",
        rate,
        fps_stored=stored,
        pose_width=int(poses.shape[1]),
        ignored=ignored,
        note="body shape (betas) ignored: neutral mean-shape skeleton used" if "betas" in ignored else "",
    )
    return [
        make_motion(
            path,
            joints=joints,
            fps=rate,
            rotations=rotations,
            root_translation=root,
            name=Path(path).stem,
            source=source,
        )
    ]
