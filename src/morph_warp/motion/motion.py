"""The motion container every layer passes around."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from morph_warp.motion.skeleton import Skeleton, smpl_skeleton


@dataclass
class Motion:
    """One motion clip in morph-warp's conventions (Z-up, metres, quaternions xyzw).

    Attributes:
        joints: (T, J, 3) float32 world joint positions, Z-up metres, floor at z = 0.
            J is 22 (HumanML3D joint set) or 24 (full SMPL); joint order is SMPL's.
        fps: frames per second of ``joints`` (and of the rotations).
        rotations: optional (T, 24, 4) float32 local joint rotations (x, y, z, w), each relative to
            its parent joint's frame, on ``skeleton``; the rest pose is all identities.
        root_translation: optional (T, 3) float32 world position of the root joint (pelvis), Z-up m.
            Present whenever ``rotations`` is.
        skeleton: the skeleton the rotations refer to (default: SMPL neutral).
        condition: the generator's condition for this clip (text prompt, music id), "" if none.
        name: a short identifier (file stem, sample index).
        source: metadata about where the clip came from (path, format, original fps, ...).
    """

    joints: np.ndarray
    fps: float
    rotations: np.ndarray | None = None
    root_translation: np.ndarray | None = None
    skeleton: Skeleton = field(default_factory=smpl_skeleton)
    condition: str = ""
    name: str = ""
    source: dict = field(default_factory=dict)

    def __post_init__(self):
        self.joints = np.asarray(self.joints, dtype=np.float32)
        if self.joints.ndim != 3 or self.joints.shape[-1] != 3:
            raise ValueError(f"joints must be (T, J, 3), got {self.joints.shape}")
        if self.joints.shape[1] not in (22, 24):
            raise ValueError(f"joints must have 22 or 24 joints, got {self.joints.shape[1]}")
        if self.rotations is not None:
            self.rotations = np.asarray(self.rotations, dtype=np.float32)
            if self.rotations.shape != (self.frame_count, self.skeleton.joint_count, 4):
                raise ValueError(f"rotations must be (T, {self.skeleton.joint_count}, 4), got {self.rotations.shape}")
            if self.root_translation is None:
                raise ValueError("rotations need root_translation")
        if self.root_translation is not None:
            self.root_translation = np.asarray(self.root_translation, dtype=np.float32)
            if self.root_translation.shape != (self.frame_count, 3):
                raise ValueError(f"root_translation must be (T, 3), got {self.root_translation.shape}")
        if not np.isfinite(self.fps) or self.fps <= 0:
            raise ValueError(f"fps must be a positive number, got {self.fps}")
        self.fps = float(self.fps)

    @property
    def frame_count(self) -> int:
        return int(self.joints.shape[0])

    @property
    def joint_count(self) -> int:
        return int(self.joints.shape[1])

    @property
    def duration(self) -> float:
        """Length in seconds (frame_count / fps)."""
        return self.frame_count / self.fps

    def copy(self, **changes) -> "Motion":
        """A copy with deep-copied arrays and the given fields replaced."""
        base = replace(
            self,
            joints=self.joints.copy(),
            rotations=None if self.rotations is None else self.rotations.copy(),
            root_translation=None if self.root_translation is None else self.root_translation.copy(),
            source=dict(self.source),
        )
        return replace(base, **changes) if changes else base

    def frames(self, start: int, stop: int) -> "Motion":
        """The sub-clip of frames [start, stop) (copied)."""
        sl = slice(start, stop)
        return self.copy(
            joints=self.joints[sl],
            rotations=None if self.rotations is None else self.rotations[sl],
            root_translation=None if self.root_translation is None else self.root_translation[sl],
        )

    def translated(self, offset) -> "Motion":
        """The same motion moved rigidly by ``offset`` (3,) metres."""
        offset = np.asarray(offset, dtype=np.float32)
        return self.copy(
            joints=self.joints + offset,
            root_translation=None if self.root_translation is None else self.root_translation + offset,
        )
