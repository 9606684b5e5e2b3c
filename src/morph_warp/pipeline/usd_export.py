"""UsdSkel export of motions (``morph-warp refine --usd FILE.usda``), with ``pxr`` from usd-core.

Stage layout (one skinned-less skeleton per clip; DCCs such as Blender, Houdini and Omniverse
import it as an animated armature):

    /Motions                          Xform, the default prim
    /Motions/<clip>                   SkelRoot; customData ``morph_warp:*`` (name, condition, fps,
                                      accepted, mpjpe_mm where given)
    /Motions/<clip>/Skeleton          Skeleton: ``joints`` (path-like tokens of the hierarchy, e.g.
                                      ``pelvis/left_hip/left_knee``), ``bindTransforms`` and
                                      ``restTransforms`` (the rest pose: joint frames aligned with the
                                      world axes), ``skel:animationSource`` -> the animation below
    /Motions/<clip>/Skeleton/Motion   SkelAnimation: ``translations`` (float3 per joint: the root's
                                      world position, the other joints' rest offsets), ``rotations``
                                      (quatf per joint, local to the parent joint), ``scales`` (1) —
                                      translations and rotations time-sampled at every frame

Time: the stage's ``timeCodesPerSecond`` and ``framesPerSecond`` are the first clip's fps; frame k
of a clip at ``fps`` sits at time code ``k * stage_fps / fps`` (so clips of other rates keep their
duration). ``startTimeCode`` 0, ``endTimeCode`` the last sample. ``metersPerUnit`` 1.

Up axis: ``"Z"`` (default) writes our frame as is, with ``upAxis = "Z"`` stage metadata; ``"Y"``
converts positions with ``frames.zup_to_yup`` and every local rotation q to R^-1 q R
(R = ``frames.YUP_TO_ZUP_QUAT``) and sets ``upAxis = "Y"``. Quaternions: ours are (x, y, z, w); Gf's
constructor takes (w, x, y, z) — Vt's numpy buffer of quatf is the in-memory (x, y, z, w) layout,
which is what is handed over here.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from morph_warp.atomic import atomic_path
from morph_warp.motion import quat
from morph_warp.motion.frames import YUP_TO_ZUP_QUAT, zup_to_yup
from morph_warp.pipeline.names import unique_names

ROOT_PATH = "/Motions"
ANIMATION_NAME = "Motion"


def prim_names(names) -> list[str]:
    """Valid, unique USD prim names for clip names (other characters become ``_``; a leading digit gets ``_``)."""
    bases = [re.sub(r"[^A-Za-z0-9_]", "_", str(name)) or "clip" for name in names]
    return unique_names("_" + b if b[0].isdigit() else b for b in bases)


def joint_paths(skeleton) -> list[str]:
    """UsdSkel joint tokens of a skeleton: each joint's name prefixed by its ancestors' (``a/b/c``)."""
    names = prim_names(skeleton.names)
    paths: list[str] = []
    for j, parent in enumerate(skeleton.parents):
        paths.append(names[j] if parent < 0 else f"{paths[parent]}/{names[j]}")
    return paths


def _local_animation(motion):
    """(rotations (T, J, 4) local xyzw, root translation (T, 3), skeleton) of a motion; IK for joint-only ones."""
    if motion.rotations is not None:
        return np.asarray(motion.rotations, np.float64), np.asarray(motion.root_translation, np.float64), motion.skeleton
    from morph_warp.motion.kinematics import inverse_kinematics
    from morph_warp.motion.skeleton import smpl_skeleton

    sk = smpl_skeleton()
    ik = inverse_kinematics(motion.joints, sk)
    return ik.rotations.astype(np.float64), ik.root_translation.astype(np.float64), sk


def _convert(rotations, root, offsets, up_axis: str):
    if up_axis == "Z":
        return rotations, root, offsets
    r = YUP_TO_ZUP_QUAT
    rotations = quat.multiply(quat.multiply(quat.conjugate(r), rotations), r)
    return rotations, zup_to_yup(root), zup_to_yup(offsets)


def _matrices(translations: np.ndarray):
    from pxr import Gf, Vt

    out = []
    for t in translations:
        m = Gf.Matrix4d(1.0)
        m.SetTranslateOnly(Gf.Vec3d(*(float(v) for v in t)))
        out.append(m)
    return Vt.Matrix4dArray(out)


def _add_clip(stage, path: str, motion, up_axis: str, stage_fps: float, info: dict) -> int:
    from pxr import UsdSkel, Vt

    rotations, root, sk = _local_animation(motion)
    offsets = np.asarray(sk.offsets, np.float64)
    rotations, root, offsets = _convert(quat.normalize(rotations), root, offsets, up_axis)
    rest_world = np.zeros_like(offsets)
    for j, parent in enumerate(sk.parents):
        rest_world[j] = offsets[j] + (rest_world[parent] if parent >= 0 else 0.0)
    tokens = joint_paths(sk)

    skel_root = UsdSkel.Root.Define(stage, path)
    for key, value in info.items():
        skel_root.GetPrim().SetCustomDataByKey(f"morph_warp:{key}", value)
    skeleton = UsdSkel.Skeleton.Define(stage, f"{path}/Skeleton")
    skeleton.CreateJointsAttr(Vt.TokenArray(tokens))
    skeleton.CreateBindTransformsAttr(_matrices(rest_world))
    skeleton.CreateRestTransformsAttr(_matrices(offsets))
    anim = UsdSkel.Animation.Define(stage, f"{path}/Skeleton/{ANIMATION_NAME}")
    anim.CreateJointsAttr(Vt.TokenArray(tokens))
    anim.CreateScalesAttr(Vt.Vec3hArray.FromNumpy(np.ones((len(tokens), 3), np.float16)))
    translations_attr = anim.CreateTranslationsAttr()
    rotations_attr = anim.CreateRotationsAttr()
    translations = np.broadcast_to(offsets, (rotations.shape[0],) + offsets.shape).astype(np.float32).copy()
    translations[:, 0] = root
    quats = np.ascontiguousarray(rotations, dtype=np.float32)  # (x, y, z, w): quatf's memory layout
    step = stage_fps / float(motion.fps)
    for k in range(rotations.shape[0]):
        time = k * step
        translations_attr.Set(Vt.Vec3fArray.FromNumpy(translations[k]), time)
        rotations_attr.Set(Vt.QuatfArray.FromNumpy(quats[k]), time)
    UsdSkel.BindingAPI.Apply(skeleton.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])
    UsdSkel.BindingAPI.Apply(skel_root.GetPrim()).CreateSkeletonRel().SetTargets([skeleton.GetPath()])
    return rotations.shape[0]


def write_usd(path, motions, up_axis: str = "Z", infos=None) -> Path:
    """Write motions as UsdSkel animations to ``path`` (``.usda`` text, ``.usdc``/``.usd`` binary), atomically.

    Args:
        path: destination file.
        motions: ``Motion`` clips; those with rotations use them (on their skeleton), joint-only
            ones are retargeted onto the SMPL neutral skeleton by inverse kinematics.
        up_axis: "Z" (our frame) or "Y" (converted; see the module docstring).
        infos: optional list (one per motion) of dicts of str/bool/int/float stored as the SkelRoot's
            ``morph_warp:<key>`` customData.

    Returns:
        ``path`` as a Path.
    """
    from pxr import Usd, UsdGeom

    if up_axis not in ("Z", "Y"):
        raise ValueError(f"up_axis must be 'Z' or 'Y', got {up_axis!r}")
    motions = list(motions)
    if not motions:
        raise ValueError("no motions to write")
    infos = list(infos) if infos is not None else [{} for _ in motions]
    stage_fps = float(motions[0].fps)
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z if up_axis == "Z" else UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetTimeCodesPerSecond(stage_fps)
    stage.SetFramesPerSecond(stage_fps)
    root = UsdGeom.Xform.Define(stage, ROOT_PATH)
    stage.SetDefaultPrim(root.GetPrim())
    end = 0.0
    for name, motion, info in zip(prim_names(m.name for m in motions), motions, infos):
        base = {"name": motion.name, "condition": motion.condition, "fps": float(motion.fps)}
        frames = _add_clip(stage, f"{ROOT_PATH}/{name}", motion, up_axis, stage_fps, {**base, **info})
        end = max(end, (frames - 1) * stage_fps / float(motion.fps))
    stage.SetStartTimeCode(0.0)
    stage.SetEndTimeCode(end)
    path = Path(path)
    with atomic_path(path) as tmp:
        if not stage.GetRootLayer().Export(str(tmp)):
            raise OSError(f"USD could not write {path}")
    return path
