"""Locomotion: walking and running at any speed and curvature, turning, side and backward steps,
stopping and starting.

A locomotion segment starts and ends standing. The pelvis follows a velocity command in its
heading frame (speed ramped up from and down to rest, a direction of travel relative to the facing,
a turn over a window of the segment and/or a constant curvature); the feet take alternating steps
at a speed-dependent cadence, each landing under its hip as the pelvis will be at that stance's
middle (the last two steps close the feet under the stopped pelvis). Walking has double support
(duty 0.62), running a flight phase (duty 0.36). The pelvis bobs, sways towards the stance foot and
turns with the stride; the chest counter-rotates and the arms swing against the legs.
"""

from __future__ import annotations

import numpy as np

from morph_warp.motion.procedural.curves import envelope, ramp
from morph_warp.motion.procedural.rig import (
    ELBOW,
    HIP,
    NECK,
    SHOULDER,
    SPINE1,
    SPINE2,
    SPINE3,
    TOE,
    left_vector,
    rig,
    to_world_xy,
)
from morph_warp.motion.procedural.steps import Step, apply_steps
from morph_warp.motion.procedural.timeline import LEFT, RIGHT, State, Timeline

DUTY = {"walk": 0.55, "run": 0.34}
PLACE_AHEAD_M = 0.04  # feet land this far ahead of under-the-hip (dorsiflexion at toe-off is the tighter limit)
FOREFOOT_PITCH = 0.4  # running lands on the forefoot, heel up (radians)
START_DELAY_S = 0.12
MAX_TURN_RATE = {"walk": 2.5, "run": 2.0}  # rad/s, peak; faster turns twist the stance hip past its range
SMOOTHSTEP_PEAK = 1.875  # peak / mean slope of the quintic smoothstep
RISE_S = {"walk": 0.6, "run": 0.9}  # seconds from rest to full pace (and back), at most 0.4 of the stepping time


def turn_duration(turn: float, style: str) -> float:
    """Shortest time, seconds, for a heading change of ``turn`` radians while stepping (the peak
    turn rate of the smoothstep profile, 1.875x its mean, stays within ``MAX_TURN_RATE``)."""
    return SMOOTHSTEP_PEAK * abs(turn) / MAX_TURN_RATE[style]


def cadence(style: str, speed: float) -> float:
    """Steps per second for a gait style ("walk" or "run") at ``speed`` m/s (adult averages)."""
    if style == "run":
        return float(np.clip(2.45 + 0.12 * speed, 2.5, 3.1))
    return float(np.clip(1.6 + 0.55 * speed, 1.6, 2.45))


def _side(s: int) -> float:
    return 1.0 if s == LEFT else -1.0


def locomotion(
    tl: Timeline,
    f0: int,
    f1: int,
    state: State,
    *,
    style: str = "walk",
    speed: float = 1.2,
    direction: float = 0.0,
    turn: float = 0.0,
    turn_window: tuple = (0.25, 0.75),
    curvature: float = 0.0,
    swing_height: float | None = None,
    arm_swing: float = 1.0,
    first_foot: int | None = None,
) -> State:
    """Fill frames [f0, f1) with a locomotion segment.

    Args:
        tl, f0, f1, state: the timeline, frame range and start state.
        style: "walk" or "run".
        speed: travel speed at full pace, m/s (0 for turning on the spot).
        direction: travel direction relative to the facing, radians (0 forwards, pi backwards,
            +pi/2 to the left, -pi/2 to the right).
        turn: heading change over the turn window, radians (+ turns left).
        turn_window: (start, end) of the turn as fractions of the stepping time.
        curvature: heading change per metre travelled, rad/m (+ curves left; 1/radius).
        swing_height: sole apex of a swing, metres (default by style and speed).
        arm_swing: scale of the arm swing.
        first_foot: LEFT or RIGHT to step first (default: the side of the travel or turn).

    Returns:
        The standing state at the end (feet together under the pelvis).
    """
    dt = 1.0 / tl.fps
    t = tl.time[f0:f1]
    t0, t_end = t[0], t[-1]
    tl.hold(f0, f1, state)
    f = cadence(style, speed)
    period = 1.0 / f
    swing = (1.0 - DUTY[style]) * 2.0 * period
    count = int(np.floor((t_end - t0 - START_DELAY_S - swing - 0.2) / period)) + 1
    if count < 2:
        return state
    lifts = t0 + START_DELAY_S + period * np.arange(count)
    lands = lifts + swing
    t_stop = lifts[-1] + 0.5 * swing

    # pelvis: heading and velocity command in the heading frame
    rise = min(RISE_S[style], 0.4 * (t_stop - t0))
    pace = ramp(t, t0, t0 + rise) * (1.0 - ramp(t, t_stop - rise, t_stop))
    distance = np.concatenate([[0.0], np.cumsum(0.5 * (pace[1:] + pace[:-1]) * speed * dt)])
    w0 = t0 + START_DELAY_S + turn_window[0] * (t_stop - t0 - START_DELAY_S)
    w1 = t0 + START_DELAY_S + turn_window[1] * (t_stop - t0 - START_DELAY_S)
    # a turn that is too quick for the stance hip's twist range is spread out (or, failing room, cut)
    need = turn_duration(turn, style)
    if w1 - w0 < need:
        lo, hi = t0 + START_DELAY_S, t_stop
        mid = np.clip(0.5 * (w0 + w1), lo + 0.5 * need, hi - 0.5 * need)
        w0, w1 = max(lo, mid - 0.5 * need), min(hi, mid + 0.5 * need)
        turn = float(np.sign(turn) * min(abs(turn), (w1 - w0) * MAX_TURN_RATE[style] / SMOOTHSTEP_PEAK))
    yaw = state.yaw + turn * ramp(t, w0, w1) + curvature * distance
    heading_v = speed * pace[:, None] * np.array([np.sin(direction), -np.cos(direction)])  # (x left, y back)
    world_v = to_world_xy(yaw, heading_v)
    xy = state.root_xy + np.concatenate([[[0.0, 0.0]], np.cumsum(0.5 * (world_v[1:] + world_v[:-1]) * dt, axis=0)])

    if first_foot is None:
        lateral = np.sin(direction) * speed
        first_foot = LEFT if (lateral > 0.05 or (abs(lateral) <= 0.05 and turn + curvature >= 0)) else RIGHT
    feet = [(first_foot + k) % 2 for k in range(count)]
    lateral_speed = abs(np.sin(direction)) * speed
    width = max(1.0, (0.08 + lateral_speed * period) / (2.0 * abs(rig().foot_offset[0, 0])))
    height = swing_height if swing_height is not None else (
        0.1 + 0.025 * speed if style == "run" else 0.05 + 0.02 * min(speed, 1.8))

    run = style == "run"
    steps = []
    for k in range(count):
        s = feet[k]
        mid = 0.5 * (lands[k] + lifts[k + 2]) if k + 2 < count else t_end
        i = min(int(round((mid - t0) * tl.fps)), len(t) - 1)
        closing = k + 2 >= count
        # land with the ankle under the hip (the rest pose has the ankles 5 cm behind it)
        ball_y = rig().offsets[HIP[s], 1] + rig().offsets[TOE[s], 1] - PLACE_AHEAD_M
        off = np.array([rig().foot_offset[s, 0] * width, rig().foot_offset[s, 1] if closing else ball_y])
        place = xy[i] + to_world_xy(yaw[i], off)
        forefoot = FOREFOOT_PITCH if (run and not closing) else 0.0
        steps.append(Step(s, lifts[k], lands[k], place, yaw[i], height, 0.15, forefoot))
    foot_xy, foot_yaw = apply_steps(tl, f0, f1, state, steps)

    # stride-synchronous pelvis and upper-body motion
    phase = (t - (lifts[0] + 0.5 * swing)) / period  # integer: mid-swing of a step
    act = ramp(t, lifts[0], lifts[0] + period) * (1.0 - ramp(t, lands[-1] - period, lands[-1]))
    a_side = _side(first_foot)  # + when the first (even) steps are the left foot's
    cos_p = np.cos(np.pi * phase)
    pace_env = pace * act
    bob = (0.035 if run else 0.012 + 0.008 * min(speed, 1.8))
    base_drop = (0.05 if run else 0.015) * envelope(t, t0, t_end, 0.5)
    if run:
        vertical = -bob * 0.5 * (1.0 + np.cos(2 * np.pi * phase))
    else:
        vertical = -bob * 0.5 * (1.0 - np.cos(2 * np.pi * phase))
    tl.height[f0:f1] = rig().standing_height - base_drop + vertical * act
    sway = (0.008 if run else 0.022) * cos_p * act
    # towards the stance foot: at integer phase the first foot swings, the other stands
    tl.root_xy[f0:f1] = xy + (-a_side * sway)[:, None] * left_vector(yaw)
    tl.yaw[f0:f1] = yaw - a_side * 0.07 * cos_p * act * min(1.0, speed + 0.3)
    tl.roll[f0:f1] = a_side * 0.03 * cos_p * act
    lean = (0.12 + 0.04 * max(speed - 2.5, 0.0)) if run else 0.03 + 0.03 * min(speed, 1.8)
    lean = lean * np.cos(direction) if np.cos(direction) > 0 else -0.03 * abs(np.cos(direction))
    tl.pitch[f0:f1] = lean * pace_env

    ang = tl.angles[f0:f1]
    twist = a_side * 0.05 * cos_p * act * min(1.0, speed + 0.3)
    for j in (SPINE1, SPINE2, SPINE3):
        ang[:, j, 2] += twist
    ang[:, SPINE1, 1] -= 0.8 * tl.roll[f0:f1]
    ang[:, NECK, 0] -= 0.6 * tl.pitch[f0:f1]
    ang[:, NECK, 2] += 0.35 * np.clip(turn, -1.0, 1.0) * envelope(t, w0 - 0.3, w1, 0.3)
    swing_amp = arm_swing * ((0.5 if run else 0.12 + 0.22 * min(speed, 1.8)) * np.cos(direction) ** 2 + 0.05)
    for s in (LEFT, RIGHT):
        # an arm swings backwards (+x) while its own leg swings forwards
        own = a_side * _side(s)  # +1 for the first foot's side
        ang[:, SHOULDER[s], 0] += own * swing_amp * cos_p * act + (-0.25 if run else 0.0) * pace_env
        forward_swing = np.maximum(-own * cos_p, 0.0) * act  # the elbow bends more as the arm swings forwards
        ang[:, ELBOW[s], 2] -= (1.25 if run else 0.15) * pace_env + (0.2 if run else 0.1) * forward_swing
        if run:
            ang[:, SHOULDER[s], 1] += 0.08 * pace_env
    tl.notes.append({"kind": "locomotion", "frames": [int(f0), int(f1)], "style": style, "speed": float(speed),
                     "direction": float(direction), "turn": float(turn), "curvature": float(curvature),
                     "cadence": f, "steps": count})
    return State(xy[-1].copy(), float(yaw[-1]), foot_xy, foot_yaw)


def stand(tl: Timeline, f0: int, f1: int, state: State) -> State:
    """Frames [f0, f1): standing still in ``state`` (neutral pose, feet planted)."""
    tl.hold(f0, f1, state)
    return state
