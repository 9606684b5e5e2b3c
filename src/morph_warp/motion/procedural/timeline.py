"""The plan of one procedural clip: what the pelvis, the feet and the upper body do, frame by frame.

Segment generators (``gait``, ``actions``, ``dance``) fill a :class:`Timeline` over their frame
range, starting from the :class:`State` the previous segment left (pelvis position and heading,
where each foot stands) and returning the state they end in. ``morph_warp.motion.procedural.build``
turns the finished timeline into joint rotations (leg inverse kinematics towards the foot targets),
then plants the feet and puts the body on the floor.

Frames: world Z-up metres, floor z = 0, headings ``yaw`` in radians about +Z (0: facing -Y).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from morph_warp.motion.procedural.rig import NEUTRAL, rig, to_world_xy

LEFT, RIGHT = 0, 1


@dataclass
class State:
    """Where a segment starts (or ended).

    Attributes:
        root_xy: (2,) pelvis horizontal position, metres.
        yaw: pelvis heading, radians.
        foot_xy: (2, 2) horizontal position of each foot's reference point (left, right), metres.
        foot_yaw: (2,) heading of each foot, radians.
    """

    root_xy: np.ndarray
    yaw: float
    foot_xy: np.ndarray
    foot_yaw: np.ndarray

    @staticmethod
    def standing(root_xy, yaw: float, width: float = 1.0) -> "State":
        """Standing with the feet in their rest places under the hips (lateral spacing x ``width``)."""
        root_xy = np.asarray(root_xy, dtype=np.float64)
        feet = neutral_feet(root_xy, yaw, width)
        return State(root_xy, float(yaw), feet, np.array([yaw, yaw], dtype=np.float64))


def neutral_feet(root_xy: np.ndarray, yaw, width: float = 1.0) -> np.ndarray:
    """(..., 2, 2) rest foot reference positions for a pelvis at ``root_xy`` (..., 2) facing ``yaw``."""
    off = rig().foot_offset * np.array([width, 1.0])  # (2, 2) heading frame
    yaw = np.asarray(yaw, dtype=np.float64)
    return np.asarray(root_xy)[..., None, :] + to_world_xy(yaw[..., None], off)


class Timeline:
    """Per-frame plan of a clip of ``frames`` frames at ``fps``.

    Attributes:
        fps: frames per second.
        time: (T,) seconds of each frame.
        root_xy: (T, 2) pelvis horizontal position, metres.
        height: (T,) pelvis height, metres (before the legs' reach and the floor are enforced).
        yaw, pitch, roll: (T,) pelvis heading, forward lean (+ leans forwards) and sideways tilt
            (+ tilts the top towards the character's left), radians; the pelvis rotation is
            Rz(yaw) Rx(pitch) Ry(roll).
        foot: (2, T, 3) each foot's reference point, the ball of the foot (the sole point below
            the toe-base joint), metres; z = 0 is on the floor.
        foot_yaw, foot_pitch: (2, T) foot heading and pitch about the ball (+ lifts the heel),
            radians; the toes' angle (``angles[:, TOE]``) keeps the toes flat when planted.
        contact: (2, T) bool, the foot is planted (stance) and must not slide.
        angles: (T, 24, 3) left-semantic per-axis joint angles, radians (``rig`` module); the
            legs' hip, knee and ankle rows are replaced by inverse kinematics.
        notes: what each segment did (kind, frames, parameters), for labels and metadata.
    """

    def __init__(self, frames: int, fps: float):
        if frames < 4:
            raise ValueError(f"a clip needs at least 4 frames, got {frames}")
        self.fps = float(fps)
        self.frames = int(frames)
        self.time = np.arange(frames) / self.fps
        self.root_xy = np.zeros((frames, 2))
        self.height = np.full(frames, rig().standing_height)
        self.yaw = np.zeros(frames)
        self.pitch = np.zeros(frames)
        self.roll = np.zeros(frames)
        self.foot = np.zeros((2, frames, 3))
        self.foot_yaw = np.zeros((2, frames))
        self.foot_pitch = np.zeros((2, frames))
        self.contact = np.ones((2, frames), dtype=bool)
        self.angles = np.broadcast_to(NEUTRAL, (frames, 24, 3)).copy()
        self.notes: list[dict] = []

    def frame_of(self, seconds: float) -> int:
        """The frame index nearest to ``seconds`` (clipped to the clip)."""
        return int(np.clip(round(seconds * self.fps), 0, self.frames))

    def hold(self, f0: int, f1: int, state: State) -> None:
        """Frames [f0, f1): pelvis and feet at rest in ``state`` (the base every segment edits)."""
        sl = slice(f0, f1)
        self.root_xy[sl] = state.root_xy
        self.yaw[sl] = state.yaw
        self.height[sl] = rig().standing_height
        self.pitch[sl] = 0.0
        self.roll[sl] = 0.0
        for s in (LEFT, RIGHT):
            self.foot[s, sl, :2] = state.foot_xy[s]
            self.foot[s, sl, 2] = 0.0
            self.foot_yaw[s, sl] = state.foot_yaw[s]
            self.foot_pitch[s, sl] = 0.0
            self.contact[s, sl] = True
        self.angles[sl] = NEUTRAL
