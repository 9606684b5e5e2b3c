"""Footsteps: a foot lifts, swings to a new place and lands there without sliding.

A swing of progress ``s`` in (0, 1) (time since lift-off over swing duration) lifts the ball of the
foot to ``height * sin(pi s)^2``; its horizontal position and heading move only between
``s = 0.15`` and ``s = 0.85`` (a quintic smoothstep), so the foot leaves and meets the floor
vertically and does not slide while it is within millimetres of it. The foot pitches about the ball
heel-up then heel-down by ``pitch * sin(2 pi s) * sin(pi s)^4`` (zero near the floor) on top of a
blend between the stance pitches before and after the swing. A step may land on the forefoot
(``stance_pitch`` > 0: the heel stays up and the toes flat); a planted foot keeps its pitch.
Outside swings the foot is planted (``contact``) where its last step put it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from morph_warp.motion.procedural.curves import bump, smoothstep, unwrap_lerp
from morph_warp.motion.procedural.rig import TOE
from morph_warp.motion.procedural.timeline import State, Timeline

SWING_MARGIN = 0.15  # share of the swing at each end with no horizontal motion
MIN_SWING_HEIGHT_M = 0.04


@dataclass
class Step:
    """One footstep.

    Attributes:
        foot: 0 left, 1 right.
        lift: lift-off time, seconds (clip time).
        land: touch-down time, seconds (> lift).
        xy: (2,) where the foot's reference point lands, metres.
        yaw: the foot's heading after landing, radians.
        height: swing apex of the ball of the foot, metres (at least 4 cm is used).
        pitch: heel-up/heel-down amplitude during the swing, radians.
        stance_pitch: the foot's pitch about the ball once landed, radians (0 flat, > 0 on the
            forefoot with the heel up).
    """

    foot: int
    lift: float
    land: float
    xy: np.ndarray
    yaw: float
    height: float = 0.07
    pitch: float = 0.2
    stance_pitch: float = 0.0


def apply_steps(tl: Timeline, f0: int, f1: int, state: State, steps: list[Step]) -> tuple[np.ndarray, np.ndarray]:
    """Write the feet (and toe angles) of frames [f0, f1) of ``tl`` from ``state`` and a list of steps.

    Each foot starts planted and flat at ``state.foot_xy``; steps of one foot must not overlap in time.

    Returns:
        foot_xy (2, 2) and foot_yaw (2,) where the feet stand at the end.
    """
    t = tl.time[f0:f1]
    xy = state.foot_xy.astype(np.float64).copy()
    yaw = state.foot_yaw.astype(np.float64).copy()
    pitch = np.zeros(2)
    for s in (0, 1):
        tl.foot[s, f0:f1, :2] = xy[s]
        tl.foot[s, f0:f1, 2] = 0.0
        tl.foot_yaw[s, f0:f1] = yaw[s]
        tl.foot_pitch[s, f0:f1] = 0.0
        tl.angles[f0:f1, TOE[s], 0] = 0.0
        tl.contact[s, f0:f1] = True
    for step in sorted(steps, key=lambda st: st.lift):
        s = step.foot
        after = t > step.lift
        swing = after & (t < step.land)
        target = np.asarray(step.xy, dtype=np.float64)
        # from lift-off on, the foot is at its new place (later steps overwrite their own frames)
        idx = np.nonzero(after)[0] + f0
        tl.foot[s, idx, :2] = target
        tl.foot[s, idx, 2] = 0.0
        tl.foot_yaw[s, idx] = step.yaw
        tl.foot_pitch[s, idx] = step.stance_pitch
        tl.angles[idx, TOE[s], 0] = -step.stance_pitch
        tl.contact[s, idx] = True
        idx = np.nonzero(swing)[0]
        if idx.size:
            p = (t[idx] - step.lift) / (step.land - step.lift)
            g = smoothstep((p - SWING_MARGIN) / (1.0 - 2.0 * SWING_MARGIN))
            base_pitch = pitch[s] + (step.stance_pitch - pitch[s]) * smoothstep(p)
            frames = idx + f0
            tl.foot[s, frames, :2] = xy[s] + (target - xy[s]) * g[:, None]
            tl.foot[s, frames, 2] = max(step.height, MIN_SWING_HEIGHT_M) * bump(p)
            tl.foot_yaw[s, frames] = unwrap_lerp(yaw[s], step.yaw, g)
            tl.foot_pitch[s, frames] = base_pitch + step.pitch * np.sin(2 * np.pi * p) * bump(p) ** 2
            tl.angles[frames, TOE[s], 0] = -base_pitch
            tl.contact[s, frames] = False
        xy[s] = target
        yaw[s] = step.yaw
        pitch[s] = step.stance_pitch
    return xy, yaw
