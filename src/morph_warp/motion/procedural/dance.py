"""Rhythmic dance-like motion: stepping patterns that land on a beat, upper-body patterns on the
same beat, a bounce that bottoms out on every beat and a hip/chest twist over two beats.

Step patterns (``STEP_PATTERNS``): "step_touch" (side step, close; other side, close),
"march" (alternate feet stepping in place), "rock" (one foot forwards and back while the other
re-steps in place, legs alternating per bar), "turn_step" (marching while turning a quarter or half
turn per bar). Arm patterns (``ARM_PATTERNS``): "pump" (alternate fists up overhead), "clap" (hands
meet in front on the beat), "swing" (arms swing forwards/backwards against each other), "sway"
(both arms raised sideways, swaying). The pelvis follows the feet (their smoothed midpoint), so the
body stays over its support.
"""

from __future__ import annotations

import numpy as np

from morph_warp.motion.procedural.arms import apply_arm, arm_keys, shoulder_point
from morph_warp.motion.procedural.curves import envelope
from morph_warp.motion.procedural.rig import (
    ELBOW,
    NECK,
    SHOULDER,
    SPINE1,
    SPINE2,
    SPINE3,
    forward_vector,
    left_vector,
    rig,
    to_world_xy,
)
from morph_warp.motion.procedural.steps import Step, apply_steps
from morph_warp.motion.procedural.timeline import LEFT, RIGHT, State, Timeline

STEP_PATTERNS = ("step_touch", "march", "rock", "turn_step")
ARM_PATTERNS = ("pump", "clap", "swing", "sway")
SWING_SHARE = 0.55  # share of a beat a dance step is in the air


def _smooth(x: np.ndarray, sigma_frames: float) -> np.ndarray:
    """Gaussian smoothing of (N, ...) along axis 0 with edge padding."""
    r = max(1, int(3 * sigma_frames))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma_frames) ** 2)
    k /= k.sum()
    pad = np.pad(x, [(r, r)] + [(0, 0)] * (x.ndim - 1), mode="edge")
    out = np.empty_like(x)
    flat = pad.reshape(pad.shape[0], -1)
    res = np.stack([np.convolve(flat[:, i], k, mode="valid") for i in range(flat.shape[1])], axis=-1)
    out[...] = res.reshape(x.shape)
    return out


def _plan_steps(
    pattern: str, beats: np.ndarray, period: float, state: State, step_size: float, turn: float
) -> list[Step]:
    off = rig().foot_offset
    centre = state.root_xy.copy()
    yaw = state.yaw
    steps = []
    swing = SWING_SHARE * period
    height = 0.045 if pattern in ("step_touch", "rock") else 0.08

    def place(foot: int, c, y) -> np.ndarray:
        return c + to_world_xy(np.asarray(y), off[foot])

    for k, b in enumerate(beats):
        beat = k % 4
        bar = k // 4
        if pattern == "step_touch":
            # beats 0-1: the leading foot steps out and the other closes; beats 2-3: both back
            lead = LEFT if bar % 2 == 0 else RIGHT
            half = (0.5 if lead == LEFT else -0.5) * step_size * left_vector(yaw) * (1.0 if beat < 2 else -1.0)
            foot = lead if beat in (0, 3) else 1 - lead
            if beat in (0, 2):
                centre = centre + half
            steps.append(Step(foot, b - swing, b, place(foot, centre, yaw) + half, yaw, height, 0.1))
            if beat in (1, 3):
                centre = centre + half
        elif pattern == "rock":
            lead = LEFT if bar % 2 == 0 else RIGHT
            fwd = forward_vector(yaw) * step_size
            if beat == 0:
                steps.append(Step(lead, b - swing, b, place(lead, centre, yaw) + fwd, yaw, height, 0.1))
            elif beat == 2:
                steps.append(Step(lead, b - swing, b, place(lead, centre, yaw), yaw, height, 0.1))
            else:
                steps.append(Step(1 - lead, b - swing, b, place(1 - lead, centre, yaw), yaw, height, 0.1))
        else:  # march, turn_step: alternate feet in place (turning per bar)
            if pattern == "turn_step":
                yaw = yaw + turn / 4.0
            foot = LEFT if k % 2 == 0 else RIGHT
            steps.append(Step(foot, b - swing, b, place(foot, centre, yaw), yaw, height, 0.15))
    return steps


def dance(tl: Timeline, f0: int, f1: int, state: State, *, bpm: float = 110.0, steps: str = "step_touch",
          arms: str = "pump", bounce: float = 0.03, step_size: float = 0.25, turn: float = np.pi / 2) -> State:
    """Dance on a beat of ``bpm`` beats per minute over frames [f0, f1).

    Args:
        steps: one of ``STEP_PATTERNS``.
        arms: one of ``ARM_PATTERNS``.
        bounce: depth of the on-beat knee bounce, metres.
        step_size: side-step / rock-step length, metres.
        turn: heading change per bar (4 beats) of "turn_step", radians (+ left).
    """
    if steps not in STEP_PATTERNS:
        raise ValueError(f"unknown dance step pattern '{steps}' (known: {', '.join(STEP_PATTERNS)})")
    if arms not in ARM_PATTERNS:
        raise ValueError(f"unknown dance arm pattern '{arms}' (known: {', '.join(ARM_PATTERNS)})")
    tl.hold(f0, f1, state)
    t0 = tl.time[f0]
    t = tl.time[f0:f1]
    period = 60.0 / bpm
    first = t0 + 0.4 + SWING_SHARE * period
    count = int(np.floor((t[-1] - 0.4 - first) / period)) + 1
    if steps != "march" and count >= 4:
        count -= count % 4
    if count < 2:
        return state
    beats = first + period * np.arange(count)
    plan = _plan_steps(steps, beats, period, state, step_size, turn)
    foot_xy, foot_yaw = apply_steps(tl, f0, f1, state, plan)

    # the pelvis rides over the feet
    sigma = 0.12 * tl.fps
    yaw = _smooth(0.5 * (tl.foot_yaw[0, f0:f1] + tl.foot_yaw[1, f0:f1]), sigma)
    mid = _smooth(0.5 * (tl.foot[0, f0:f1, :2] + tl.foot[1, f0:f1, :2]), sigma)
    rest_mid = 0.5 * (rig().foot_offset[0] + rig().foot_offset[1])
    env = envelope(t, t0, t[-1], 0.6)
    beat_phase = (t - beats[0]) / period
    sway = 0.02 * np.sin(np.pi * beat_phase) * env
    tl.root_xy[f0:f1] = mid - to_world_xy(yaw, np.broadcast_to(rest_mid, mid.shape)) + sway[:, None] * left_vector(yaw)
    tl.yaw[f0:f1] = yaw + 0.08 * np.sin(np.pi * beat_phase) * env
    tl.height[f0:f1] -= bounce * 0.5 * (1.0 + np.cos(2 * np.pi * beat_phase)) * env + 0.01 * env
    tl.roll[f0:f1] = 0.03 * np.sin(np.pi * beat_phase) * env
    for j in (SPINE1, SPINE2, SPINE3):
        tl.angles[f0:f1, j, 2] -= 0.05 * np.sin(np.pi * beat_phase) * env
    tl.angles[f0:f1, NECK, 0] += 0.07 * np.cos(2 * np.pi * beat_phase) * env

    # arms on the beat
    ang = tl.angles[f0:f1]
    if arms in ("pump", "clap"):
        keys = np.concatenate([[t0], beats - 0.5 * period, beats, [t[-1]]])
        for s in (LEFT, RIGHT):
            sp = shoulder_point(s)
            if arms == "pump":
                up, bent = sp + np.array([0.06, -0.1, 0.45]), sp + np.array([0.08, -0.2, -0.05])
                p_up, p_bent = np.array([1.0, 0.3, 0.0]), np.array([0.6, 0.3, -1.0])
                is_up = (np.arange(count) + s) % 2 == 0
                on = [up if u else bent for u in is_up]
                on_p = [p_up if u else p_bent for u in is_up]
                mid_w = [0.5 * (up + bent)] * count
                mid_p = [np.array([0.8, 0.3, -0.5])] * count
            else:
                closed = np.array([0.03, -0.33, sp[2] - 0.12])  # hands together in front of the chest
                opened = sp + np.array([0.12, -0.28, -0.12])
                on, on_p = [closed] * count, [np.array([0.8, 0.4, -1.0])] * count
                mid_w, mid_p = [opened] * count, [np.array([0.8, 0.4, -1.0])] * count
            wr = np.stack([on[0]] + [w for pair in zip(mid_w, on) for w in pair] + [on[-1]])
            po = np.stack([on_p[0]] + [p for pair in zip(mid_p, on_p) for p in pair] + [on_p[-1]])
            sh, el = arm_keys(t, s, keys, wr, po)
            apply_arm(ang, s, sh, el, envelope(t, t0, t[-1], 0.5))
    elif arms == "swing":
        osc = np.cos(np.pi * beat_phase) * env
        for s in (LEFT, RIGHT):
            sign = 1.0 if s == LEFT else -1.0
            ang[:, SHOULDER[s], 0] += 0.8 * sign * osc
            ang[:, ELBOW[s], 2] -= 1.2 * env
    else:  # sway
        osc = np.sin(0.5 * np.pi * beat_phase) * env
        for s in (LEFT, RIGHT):
            ang[:, SHOULDER[s], 1] -= 1.0 * env
            ang[:, SHOULDER[s], 2] += 0.35 * osc * (1.0 if s == LEFT else -1.0)
            ang[:, ELBOW[s], 2] -= 0.6 * env
        for j in (SPINE1, SPINE2, SPINE3):
            ang[:, j, 1] += 0.06 * osc
    tl.notes.append({"kind": "dance", "frames": [int(f0), int(f1)], "bpm": float(bpm), "steps": steps, "arms": arms,
                     "beats": int(count)})
    return State(mid[-1] - to_world_xy(yaw[-1], rest_mid), float(yaw[-1]), foot_xy, foot_yaw)
