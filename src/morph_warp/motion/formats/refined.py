"""The output of ``morph-warp refine``: a versioned ``.npz`` of refined clips, read without pickle.

Each clip holds the input as read, the simulated (refined) motion at the input's frame rate, and
the imitation-selection verdict. The *selected* motion of a clip is the refined one when
``accepted``, else the input (the Morph paper's imitation selection); ``read`` returns the selected
motions, so ``read_motions`` / ``morph-warp eval`` / training take a refine output like any motion file.

Schema, version 1 (every value a plain numpy array: ``np.load(allow_pickle=False)`` reads it).
T is the input's frame count, J its joints (22 or 24), T' the refined frames (T' = T unless the
simulation failed early, then T' < T), K = 24 SMPL bodies/joints.

=====================================  =============  ====================================================
key                                    dtype, shape   meaning
=====================================  =============  ====================================================
``format``                             str, ()        ``"morph-warp-refined"``
``version``                            int64, ()      1
``up_axis``                            str, ()        ``"Z"`` (our frame) or ``"Y"`` (see below)
``clip_count``                         int64, ()      N >= 1
``meta_json``                          str, ()        JSON object: run settings (``tau_m``, ``checkpoint``,
                                                      ``device``, ``seed``, ``control_hz``, ``ifr``, versions)
``clip_<i>/name``                      str, ()        clip name
``clip_<i>/condition``                 str, ()        the generator's condition (text prompt, music id; "" if none)
``clip_<i>/fps``                       float64, ()    frame rate of every per-frame array of the clip
``clip_<i>/source_json``               str, ()        the input's ``Motion.source`` as JSON
``clip_<i>/input_joints``              float32,       the input as read: world joint positions, metres,
                                       (T, J, 3)      SMPL order
``clip_<i>/joints``                    float32,       the selected motion's joints: ``refined_joints`` when
                                       (T, J|K, 3)    accepted, else ``input_joints`` (derived, for
                                                      readers that want only the result)
``clip_<i>/refined_joints``            float32,       simulated body origins (body j = SMPL joint j),
                                       (T', K, 3)     world metres: forward kinematics of
                                                      ``refined_rotations`` on the SMPL neutral skeleton
``clip_<i>/refined_body_q``            float32,       simulated body transforms (px, py, pz, qx, qy, qz,
                                       (T', K, 7)     qw), world; orientation = global joint rotation
``clip_<i>/refined_rotations``         float32,       local joint rotations (x, y, z, w), each relative
                                       (T', K, 4)     to its parent, SMPL neutral skeleton (rest: identity)
``clip_<i>/refined_root_translation``  float32,       pelvis position, world metres
                                       (T', 3)
``clip_<i>/mpjpe_mm``                  float64, ()    MPJPE between the preprocessed input and the refined
                                                      motion over their T' common frames, mm
``clip_<i>/accepted``                  bool, ()       imitation selection kept the refined motion
``clip_<i>/failed``                    bool, ()       the simulation terminated early (MPJPE > 0.5 m or a
                                                      non-finite state); never accepted
``clip_<i>/simulated_frames``          int64, ()      frames simulated at the policy rate before the end
                                                      or the failure
``clip_<i>/metrics_before_json``       str, ()        metrics of the input (``morph_warp.metrics.motion_metrics``)
``clip_<i>/metrics_after_json``        str, ()        metrics of the selected motion
``clip_<i>/metrics_refined_json``      str, ()        metrics of the refined motion (``null`` when T' < 4)
=====================================  =============  ====================================================

``<i>`` is the clip index with four digits (``clip_0000``). Metrics JSON holds floats in the units
of their names (``penetrate_mm``, ``float_mm``, ``skate_mm``, ``pfc``...); NaN is written as null.

Frames: with ``up_axis = "Z"`` positions are our world frame (Z-up, floor z = 0). With ``"Y"``
(``morph-warp refine --keep-convention`` on Y-up inputs such as HumanML3D) every position is
converted with ``frames.zup_to_yup`` ((x, y, z) -> (x, z, -y)) and every quaternion q (local and
global) to R^-1 q R with R = ``frames.YUP_TO_ZUP_QUAT``, so forward kinematics on the Y-up skeleton
gives the Y-up positions. Reading always returns our Z-up frame.

Files are written atomically (a temporary file in the same directory, then ``os.replace``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from morph_warp.errors import InputError
from morph_warp.motion import quat
from morph_warp.motion.formats._common import atomic_write, check_array, check_fps, make_motion
from morph_warp.motion.formats.ours import load_npz_arrays
from morph_warp.motion.frames import YUP_TO_ZUP_QUAT, yup_to_zup, zup_to_yup
from morph_warp.motion.motion import Motion
from morph_warp.motion.skeleton import SMPL_JOINT_COUNT, smpl_skeleton

FORMAT_TAG = "morph-warp-refined"
VERSION = 1
UP_AXES = ("Z", "Y")
MIN_METRIC_FRAMES = 4


@dataclass
class RefinedClip:
    """One refined clip in our Z-up frame (see the module docstring for every array's meaning).

    Attributes:
        name, condition: the input clip's name and generator condition.
        fps: frame rate of the input and of the refined arrays (Hz).
        input_joints: (T, J, 3) float32 input joints as read, world Z-up metres, J in {22, 24}.
        refined_joints: (T', 24, 3) float32 simulated body origins, world Z-up metres.
        refined_body_q: (T', 24, 7) float32 simulated body transforms (px, py, pz, qx, qy, qz, qw).
        refined_rotations: (T', 24, 4) float32 local joint rotations (x, y, z, w), SMPL neutral skeleton.
        refined_root_translation: (T', 3) float32 pelvis position, world Z-up metres.
        mpjpe_mm: MPJPE (mm) between the preprocessed input and the refined motion (T' frames).
        accepted: the refined motion is the selected one (then T' = T and not failed).
        failed: the simulation terminated before the clip's end.
        simulated_frames: frames simulated at the policy rate.
        metrics_before, metrics_after: metrics of the input and of the selected motion.
        metrics_refined: metrics of the refined motion, None when T' < 4.
        source: the input's ``Motion.source``.
    """

    name: str
    condition: str
    fps: float
    input_joints: np.ndarray
    refined_joints: np.ndarray
    refined_body_q: np.ndarray
    refined_rotations: np.ndarray
    refined_root_translation: np.ndarray
    mpjpe_mm: float
    accepted: bool
    failed: bool
    simulated_frames: int
    metrics_before: dict
    metrics_after: dict
    metrics_refined: dict | None = None
    source: dict = field(default_factory=dict)

    def __post_init__(self):
        self.input_joints = np.asarray(self.input_joints, np.float32)
        self.refined_joints = np.asarray(self.refined_joints, np.float32)
        self.refined_body_q = np.asarray(self.refined_body_q, np.float32)
        self.refined_rotations = np.asarray(self.refined_rotations, np.float32)
        self.refined_root_translation = np.asarray(self.refined_root_translation, np.float32)
        t, k = self.input_joints.shape[0], SMPL_JOINT_COUNT
        tr = self.refined_joints.shape[0]
        expected = (
            (self.input_joints, (t, self.input_joints.shape[1], 3), "input_joints"),
            (self.refined_joints, (tr, k, 3), "refined_joints"),
            (self.refined_body_q, (tr, k, 7), "refined_body_q"),
            (self.refined_rotations, (tr, k, 4), "refined_rotations"),
            (self.refined_root_translation, (tr, 3), "refined_root_translation"),
        )
        for array, shape, name in expected:
            if array.shape != shape:
                raise ValueError(f"{name} must be {shape}, got {array.shape}")
        if self.input_joints.ndim != 3 or self.input_joints.shape[1] not in (22, 24) or t < 1:
            raise ValueError(f"input_joints must be (T >= 1, 22|24, 3), got {self.input_joints.shape}")
        if tr > t:
            raise ValueError(f"the refined motion has {tr} frames, more than the input's {t}")
        self.accepted, self.failed = bool(self.accepted), bool(self.failed)
        if self.accepted and (self.failed or tr != t):
            raise ValueError("an accepted clip must have been simulated to its end (T' = T, not failed)")
        self.fps = float(self.fps)
        self.mpjpe_mm = float(self.mpjpe_mm)
        self.simulated_frames = int(self.simulated_frames)

    @property
    def joints(self) -> np.ndarray:
        """The selected motion's joints: (T, 24, 3) refined when accepted, else the (T, J, 3) input."""
        return self.refined_joints if self.accepted else self.input_joints

    def refined_motion(self) -> Motion:
        """The refined motion as a Motion (rotations on the SMPL neutral skeleton)."""
        return Motion(joints=self.refined_joints, fps=self.fps, rotations=self.refined_rotations,
                      root_translation=self.refined_root_translation, condition=self.condition, name=self.name,
                      source=dict(self.source, refined=True))

    def selected_motion(self) -> Motion:
        """The selected motion: :meth:`refined_motion` when accepted, else the input joints."""
        if self.accepted:
            return self.refined_motion()
        return Motion(joints=self.input_joints, fps=self.fps, condition=self.condition, name=self.name,
                      source=dict(self.source, refined=False))


@dataclass
class RefinedFile:
    """A whole refine output: its clips (Z-up), the run settings and the file's up axis."""

    clips: list
    meta: dict
    up_axis: str = "Z"


# ---------------------------------------------------------------------------------------- frame change


def _conjugate_by(q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """r^-1 q r for quaternions q (..., 4) and one rotation r (4,)."""
    return quat.multiply(quat.multiply(quat.conjugate(r), q), r)


def _positions_out(p: np.ndarray, up: str) -> np.ndarray:
    return zup_to_yup(p) if up == "Y" else p


def _positions_in(p: np.ndarray, up: str) -> np.ndarray:
    return yup_to_zup(p) if up == "Y" else p


def _quats_out(q: np.ndarray, up: str) -> np.ndarray:
    return _conjugate_by(q, YUP_TO_ZUP_QUAT) if up == "Y" else q


def _quats_in(q: np.ndarray, up: str) -> np.ndarray:
    return _conjugate_by(q, quat.conjugate(YUP_TO_ZUP_QUAT)) if up == "Y" else q


def _body_q(q: np.ndarray, up: str, out: bool) -> np.ndarray:
    pos = (_positions_out if out else _positions_in)(q[..., :3], up)
    rot = (_quats_out if out else _quats_in)(q[..., 3:], up)
    return np.concatenate([pos, rot], axis=-1)


# ---------------------------------------------------------------------------------------------- writing


def _key(i: int, name: str) -> str:
    return f"clip_{i:04d}/{name}"


def json_safe(value):
    """``value`` with numpy values as Python ones, NaN/inf as None and unknown objects as str (for strict JSON)."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return str(value)


def _dumps(value) -> str:
    return json.dumps(json_safe(value), allow_nan=False)


def clip_arrays(i: int, clip: RefinedClip, up_axis: str = "Z") -> dict:
    """The npz entries of clip ``i`` (keys ``clip_<i>/...``) in the frame ``up_axis``."""
    f32 = np.float32
    arrays = {
        "name": np.array(clip.name),
        "condition": np.array(clip.condition),
        "fps": np.array(clip.fps, np.float64),
        "source_json": np.array(_dumps(clip.source)),
        "input_joints": _positions_out(clip.input_joints, up_axis).astype(f32),
        "joints": _positions_out(clip.joints, up_axis).astype(f32),
        "refined_joints": _positions_out(clip.refined_joints, up_axis).astype(f32),
        "refined_body_q": _body_q(clip.refined_body_q, up_axis, out=True).astype(f32),
        "refined_rotations": _quats_out(clip.refined_rotations, up_axis).astype(f32),
        "refined_root_translation": _positions_out(clip.refined_root_translation, up_axis).astype(f32),
        "mpjpe_mm": np.array(clip.mpjpe_mm, np.float64),
        "accepted": np.array(clip.accepted),
        "failed": np.array(clip.failed),
        "simulated_frames": np.array(clip.simulated_frames, np.int64),
        "metrics_before_json": np.array(_dumps(clip.metrics_before)),
        "metrics_after_json": np.array(_dumps(clip.metrics_after)),
        "metrics_refined_json": np.array(_dumps(clip.metrics_refined)),
    }
    return {_key(i, k): v for k, v in arrays.items()}


def write(path, clips: list[RefinedClip], meta: dict | None = None, up_axis: str = "Z") -> Path:
    """Write refined clips to ``path`` (schema in the module docstring), atomically.

    Args:
        path: destination ``.npz``; its directory is created if missing.
        clips: one or more RefinedClips (Z-up).
        meta: run settings stored as ``meta_json`` (JSON-able values; NaN becomes null).
        up_axis: "Z" (our frame) or "Y" (positions and rotations converted, see the module docstring).

    Returns:
        The written path.
    """
    if up_axis not in UP_AXES:
        raise ValueError(f"up_axis must be one of {UP_AXES}, got {up_axis!r}")
    if len(clips) == 0:
        raise InputError(path, "nothing to write: no refined clips")
    arrays = {
        "format": np.array(FORMAT_TAG),
        "version": np.array(VERSION, np.int64),
        "up_axis": np.array(up_axis),
        "clip_count": np.array(len(clips), np.int64),
        "meta_json": np.array(_dumps(meta or {})),
    }
    for i, clip in enumerate(clips):
        arrays.update(clip_arrays(i, clip, up_axis))
    return atomic_write(path, lambda fh: np.savez(fh, **arrays))


# ---------------------------------------------------------------------------------------------- reading


def _load(path) -> dict:
    return load_npz_arrays(path)


def _get(path, arrays: dict, key: str, kind: str, what: str = "") -> np.ndarray:
    if key not in arrays:
        raise InputError(path, f"missing array '{key}'")
    a = arrays[key]
    if a.shape != () or a.dtype.kind not in kind:
        raise InputError(path, f"'{key}' must be {what or 'a scalar'}")
    return a


def _json(path, arrays: dict, key: str):
    try:
        return json.loads(str(_get(path, arrays, key, "U", "a string")))
    except json.JSONDecodeError:
        raise InputError(path, f"'{key}' is not valid JSON") from None


def _metrics(path, arrays: dict, key: str, optional: bool = False):
    value = _json(path, arrays, key)
    if value is None and optional:
        return None
    if not isinstance(value, dict):
        raise InputError(path, f"'{key}' must be a JSON object")
    return value


def _read_clip(path, arrays: dict, i: int, up: str) -> RefinedClip:
    def k(name):
        return _key(i, name)

    def array(name, shape):
        if k(name) not in arrays:
            raise InputError(path, f"missing array '{k(name)}'")
        return check_array(path, arrays[k(name)], f"clip {i} {name}", shape)

    fps = check_fps(path, float(_get(path, arrays, k("fps"), "fiu", "a number")))
    inp = array("input_joints", (None, (22, 24), 3))
    t_ref = array("refined_joints", (None, SMPL_JOINT_COUNT, 3)).shape[0]

    def refined(name, tail):
        return array(name, (t_ref, *tail))

    accepted = bool(_get(path, arrays, k("accepted"), "b", "a boolean"))
    failed = bool(_get(path, arrays, k("failed"), "b", "a boolean"))
    source = _json(path, arrays, k("source_json"))
    try:
        return RefinedClip(
            name=str(_get(path, arrays, k("name"), "U", "a string")),
            condition=str(_get(path, arrays, k("condition"), "U", "a string")),
            fps=fps,
            input_joints=_positions_in(inp, up),
            refined_joints=_positions_in(refined("refined_joints", (SMPL_JOINT_COUNT, 3)), up),
            refined_body_q=_body_q(refined("refined_body_q", (SMPL_JOINT_COUNT, 7)), up, out=False),
            refined_rotations=_quats_in(refined("refined_rotations", (SMPL_JOINT_COUNT, 4)), up),
            refined_root_translation=_positions_in(refined("refined_root_translation", (3,)), up),
            mpjpe_mm=float(_get(path, arrays, k("mpjpe_mm"), "f", "a number")),
            accepted=accepted,
            failed=failed,
            simulated_frames=int(_get(path, arrays, k("simulated_frames"), "iu", "an integer")),
            metrics_before=_metrics(path, arrays, k("metrics_before_json")),
            metrics_after=_metrics(path, arrays, k("metrics_after_json")),
            metrics_refined=_metrics(path, arrays, k("metrics_refined_json"), optional=True),
            source=source if isinstance(source, dict) else {},
        )
    except ValueError as err:
        raise InputError(path, f"clip {i}: {err}") from None


def read_refined(path) -> RefinedFile:
    """Read a whole refine output (every clip converted to our Z-up frame).

    Raises:
        InputError: not a refine output, a newer version, or malformed arrays.
    """
    arrays = _load(path)
    if str(arrays.get("format", "")) != FORMAT_TAG:
        raise InputError(path, f"not a {FORMAT_TAG} file")
    version = int(_get(path, arrays, "version", "iu", "an integer"))
    if version != VERSION:
        raise InputError(path, f"{FORMAT_TAG} version {version} is not supported (this morph-warp reads version {VERSION})")
    up = str(_get(path, arrays, "up_axis", "U", "a string"))
    if up not in UP_AXES:
        raise InputError(path, f"up_axis must be one of {', '.join(UP_AXES)}, got {up!r}")
    count = int(_get(path, arrays, "clip_count", "iu", "an integer"))
    if count < 1:
        raise InputError(path, "file holds no clips")
    meta = _json(path, arrays, "meta_json")
    return RefinedFile(clips=[_read_clip(path, arrays, i, up) for i in range(count)],
                       meta=meta if isinstance(meta, dict) else {}, up_axis=up)


def read(path, fps: float | None = None) -> list[Motion]:
    """The selected motion of every clip of a refine output (``morph_warp.motion.formats`` reader).

    Args:
        path: the ``.npz``.
        fps: overrides the stored frame rate (it does not resample).

    Returns:
        Motions in our Z-up frame: accepted clips with the refined joints (24), rotations and root
        translation on the SMPL neutral skeleton; rejected ones with the input joints. ``source``
        holds path, format "refined", fps_in, the file's ``up_axis``, ``accepted`` and the stored source.
    """
    data = read_refined(path)
    out = []
    for clip in data.clips:
        rate = clip.fps if fps is None else check_fps(path, fps)
        m = clip.selected_motion()
        source = {"path": str(path), "format": "refined", "fps_in": rate, "up_axis": data.up_axis,
                  "accepted": clip.accepted, "stored": clip.source}
        out.append(make_motion(path, joints=m.joints, fps=rate, rotations=m.rotations, root_translation=m.root_translation,
                               skeleton=smpl_skeleton(), condition=m.condition, name=m.name, source=source))
    return out
