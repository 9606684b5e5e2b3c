"""HumanML3D / MoMask joint-position files: one ``.npy`` float array (T, 22, 3) per clip.

File layout: float32 (T, 22, 3) joint centres in the HumanML3D (= first 22 SMPL) joint order,
metres, Y-up (+Y up, +Z the character's forward), floor at y = 0. HumanML3D is 20 fps and the
file does not say, so 20 is the default. Reading converts to our Z-up frame with
``frames.yup_to_zup``; writing converts back with ``frames.zup_to_yup``.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from morph_warp.errors import InputError
from morph_warp.motion.formats._common import (
    atomic_write,
    check_array,
    check_fps,
    load_numeric_npy,
    make_motion,
    source_dict,
)
from morph_warp.motion.frames import yup_to_zup, zup_to_yup
from morph_warp.motion.motion import Motion
from morph_warp.motion.skeleton import HUMANML3D_JOINT_COUNT

DEFAULT_FPS = 20.0


def caption_line(text: str) -> str:
    """One HumanML3D ``texts/NAME.txt`` line: ``caption#tokens#0.0#0.0`` (the whole clip).

    HumanML3D tags each token with its part of speech (``word/POS``); we have no tagger, so tokens
    are the caption's lower-cased words tagged ``OTHER`` (the tag HumanML3D's loaders use for words
    outside their part-of-speech list).
    """
    caption = " ".join(str(text).replace("#", " ").split())
    tokens = " ".join(f"{w}/OTHER" for w in re.findall(r"[a-z0-9']+", caption.lower()))
    return f"{caption}#{tokens}#0.0#0.0"


def joints_from_yup(path, joints_yup, fps: float, name: str, condition: str, source: dict) -> Motion:
    """A Motion from (T, 22, 3) Y-up joint positions in metres (validated; InputError if bad)."""
    joints = check_array(path, joints_yup, "joints", (None, HUMANML3D_JOINT_COUNT, 3))
    return make_motion(path, joints=yup_to_zup(joints), fps=fps, name=name, condition=condition, source=source)


def read(path, fps: float | None = None) -> list[Motion]:
    """Read a HumanML3D joints ``.npy``.

    Args:
        path: file holding a float (T, 22, 3) array, Y-up metres.
        fps: frame rate of the file (default 20, HumanML3D's).

    Returns:
        One Motion: joints (T, 22, 3) float32 Z-up metres, ``name`` the file stem.
    """
    rate = check_fps(path, DEFAULT_FPS if fps is None else fps)
    array = load_numeric_npy(path)
    return [joints_from_yup(path, array, rate, Path(path).stem, "", source_dict(path, "humanml3d", rate))]


def write(path, motions: list[Motion]) -> Path:
    """Write one Motion as a HumanML3D joints ``.npy``: float32 (T, 22, 3), Y-up metres.

    A 24-joint motion is cut to its first 22 joints. The file does not store fps (HumanML3D's is 20).
    Raises InputError unless exactly one motion is given.
    """
    if len(motions) != 1:
        raise InputError(path, f"a HumanML3D joints file holds one clip, got {len(motions)}")
    joints = zup_to_yup(motions[0].joints[:, :HUMANML3D_JOINT_COUNT]).astype(np.float32)
    return atomic_write(path, lambda fh: np.save(fh, joints, allow_pickle=False))
