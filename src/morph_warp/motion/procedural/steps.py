"""Footsteps: a foot lifts, swings to a new place and lands there, flat, without sliding.

A swing of progress ``s`` in (0, 1) (time since lift-off over swing duration) lifts the foot's
sole reference point to ``height * sin(pi s)^2``; its horizontal position and heading move only
between ``s = 0.15`` and ``s = 0.85`` (a quintic smoothstep), so the foot leaves and meets the floor
vertically and does not slide while it is within millimetres of it. The foot pitches toes-down
then toes-up by ``pitch * sin(2 pi s) * sin(pi s)^4`` (zero near the floor). Outside swings the foot
is planted (``contact``) where its last step put it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from morph_warp.motion.procedural.curves import bump, smoothstep, unwrap_lerp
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
        height: swing apex of the sole, metres (at least 4 cm is used).
        pitch: toe-down/toe-up amplitude during the swing, radians.
    """

    foot: int
    lift: float
    land: float
    xy: np.ndarray
    yaw: float
    height: float = 0.07
    pitch: float = 0.2


def apply_steps(tl: Timeline, f0: int, f1: int, state: State, steps: list[Step]) -> tuple[np.ndarray, np.ndarray]:
    """Write the feet of frames [f0, f1) of ``tl`` from ``state`` and a list of steps.

    Each foot starts planted at ``state.foot_xy``; steps of one foot must not overlap in time.

    Returns:
        foot_xy (2, 2) and foot_yaw (2,) where the feet stand at the end.
    """
    t = tl.time[f0:f1]
    xy = state.foot_xy.astype(np.float64).copy()
    yaw = state.foot_yaw.astype(np.float64).copy()
    for s in (0, 1):
        tl.foot[s, f0:f1, :2] = xy[s]
        tl.foot[s, f0:f1, 2] = 0.0
        tl.foot_yaw[s, f0:f1] = yaw[s]
        tl.foot_pitch[s, f0:f1] = 0.0
        tl.contact[s, f0:f1] = True
    for step in sorted(steps, key=lambda st: st.lift):
        s = step.foot
        after = t > step.lift
        swing = after & (t < step.land)
        target = np.asarray(step.xy, dtype=np.float64)
        # from lift-off on, the foot is at its new place (later steps overwrite their own frames)
        idx = np.nonzero(after)[0] + f0
        tl.foot[s, idx, :2] = target
        tl.foot_yaw[s, idx] = step.yaw
        idx = np.nonzero(swing)[0]
        if idx.size:
            p = (t[idx] - step.lift) / (step.land - step.lift)
            g = smoothstep((p - SWING_MARGIN) / (1.0 - 2.0 * SWING_MARGIN))
            frames = idx + f0
            tl.foot[s, frames, :2] = xy[s] + (target - xy[s]) * g[:, None]
            tl.foot[s, frames, 2] = max(step.height, MIN_SWING_HEIGHT_M) * bump(p)
            tl.foot_yaw[s, frames] = unwrap_lerp(yaw[s], step.yaw, g)
            tl.foot_pitch[s, frames] = step.pitch * np.sin(2 * np.pi * p) * bump(p) ** 2
            tl.contact[s, frames] = False
        xy[s] = target
        yaw[s] = step.yaw
    return xy, yaw
