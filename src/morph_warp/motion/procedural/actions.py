"""Actions on the spot: idle variations, jumps, one-legged hops, squats, kicks and arm gestures
(wave, throw, punch, reach).

Every action starts and ends in the neutral standing pose over the feet it found, so actions and
locomotion chain freely. Each ``<action>_duration(**params)`` gives the seconds the action needs;
the segment function spreads the action over the frames it is given (extra time is spent standing).
Times inside are seconds from the segment's start; distances are metres in the heading frame
(x left, y back, z up); arm targets are chest-frame, left-semantic (``arms`` module).
"""

from __future__ import annotations

import numpy as np

from morph_warp.motion.procedural.arms import apply_arm, arm_keys, neutral_elbow_dir, neutral_wrist, shoulder_point
from morph_warp.motion.procedural.curves import bump, envelope, hermite, ramp, smooth_noise, smoothstep, tween
from morph_warp.motion.procedural.rig import (
    ELBOW,
    HEAD,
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
from morph_warp.motion.procedural.timeline import LEFT, RIGHT, State, Timeline

GRAVITY = 9.81
SPINE = (SPINE1, SPINE2, SPINE3)


def _note(tl: Timeline, kind: str, f0: int, f1: int, **params) -> None:
    tl.notes.append({"kind": kind, "frames": [int(f0), int(f1)], **params})


def _neutral_arm_keys(side: int) -> tuple[np.ndarray, np.ndarray]:
    return neutral_wrist(side), neutral_elbow_dir(side)


def _arm_from_keys(tl: Timeline, f0: int, f1: int, side: int, times, wrists, poles, t0: float) -> None:
    """Blend a keyframed arm (keys start and end at the neutral wrist) into frames [f0, f1)."""
    t = tl.time[f0:f1] - t0
    sh, el = arm_keys(t, side, times, np.asarray(wrists, dtype=np.float64), np.asarray(poles, dtype=np.float64))
    weight = envelope(t, times[0], times[-1], min(0.25, 0.5 * (times[1] - times[0])))
    apply_arm(tl.angles[f0:f1], side, sh, el, weight)


def _twist(tl: Timeline, f0: int, f1: int, amount: np.ndarray) -> None:
    """Turn the chest by ``amount`` (N,) radians (+ to the left), spread over the three spine joints."""
    for j in SPINE:
        tl.angles[f0:f1, j, 2] += amount / 3.0


def _bend(tl: Timeline, f0: int, f1: int, amount: np.ndarray) -> None:
    """Bend the spine forwards by ``amount`` (N,) radians, spread over the three spine joints."""
    for j in SPINE:
        tl.angles[f0:f1, j, 0] += amount / 3.0


# --- idle ---------------------------------------------------------------------------------------

IDLE_VARIANTS = ("still", "look_around", "shift_weight", "stretch")


def idle(tl: Timeline, f0: int, f1: int, state: State, *, variant: str = "still", seed: int = 0) -> State:
    """Standing idle: breathing and postural sway, plus the variant's action.

    Variants: "still" (sway and breathing only), "look_around" (the head turns left and right),
    "shift_weight" (the pelvis moves over one foot, then the other), "stretch" (both arms up
    overhead, then down).
    """
    rng = np.random.default_rng(seed)
    tl.hold(f0, f1, state)
    t = tl.time[f0:f1] - tl.time[f0]
    dur = t[-1] if t.size > 1 else 0.0
    env = envelope(t, 0.0, dur, 0.6)
    sway = smooth_noise(t, rng, 0.25, 2) * 0.012
    tl.root_xy[f0:f1] += sway * env[:, None]
    breath = np.sin(2 * np.pi * rng.uniform(0.2, 0.3) * t + rng.uniform(0, 2 * np.pi))
    tl.angles[f0:f1, SPINE3, 0] += -0.025 * breath * env
    tl.angles[f0:f1, NECK, 0] += 0.02 * breath * env
    look = smooth_noise(t, rng, 0.15, 2) * np.array([0.06, 0.12])
    tl.angles[f0:f1, HEAD, 0] += look[:, 0] * env
    tl.angles[f0:f1, HEAD, 2] += look[:, 1] * env
    for side in (LEFT, RIGHT):
        tl.angles[f0:f1, SHOULDER[side], 0] += 0.04 * smooth_noise(t, rng, 0.2)[:, 0] * env
    if variant == "look_around" and dur > 2.0:
        n = max(2, int(dur / 1.6))
        keys = np.linspace(0.4, dur - 0.4, n + 2)
        yaw = np.concatenate([[0.0], rng.uniform(0.45, 0.9, n) * np.where(np.arange(n) % 2 == 0, 1.0, -1.0), [0.0]])
        yaw *= 1.0 if rng.random() < 0.5 else -1.0
        turn = tween(t, keys, yaw)
        tl.angles[f0:f1, NECK, 2] += 0.45 * turn
        tl.angles[f0:f1, HEAD, 2] += 0.45 * turn
        _twist(tl, f0, f1, 0.25 * turn)
    elif variant == "shift_weight" and dur > 2.0:
        n = max(2, int(dur / 2.0))
        keys = np.linspace(0.5, dur - 0.5, n + 2)
        side = np.concatenate([[0.0], np.where(np.arange(n) % 2 == 0, 1.0, -1.0) * rng.uniform(0.6, 1.0, n), [0.0]])
        side *= 1.0 if rng.random() < 0.5 else -1.0
        shift = tween(t, keys, side)
        tl.root_xy[f0:f1] += (0.06 * shift)[:, None] * left_vector(state.yaw)
        tl.roll[f0:f1] += -0.05 * shift
        tl.angles[f0:f1, SPINE1, 1] += 0.04 * shift
    elif variant == "stretch" and dur > 2.5:
        up = min(1.2, 0.3 * dur)
        times = [0.3, 0.3 + up, dur - 0.3 - up, dur - 0.3]
        for side in (LEFT, RIGHT):
            s = shoulder_point(side)
            w0, p0 = _neutral_arm_keys(side)
            top, pole = s + np.array([0.04, -0.03, 0.48]), np.array([1.0, 0.3, 0.0])
            _arm_from_keys(tl, f0, f1, side, times, [w0, top, top, w0], [p0, pole, pole, p0], tl.time[f0])
        reach = tween(t, times, [0.0, 1.0, 1.0, 0.0])
        _bend(tl, f0, f1, -0.15 * reach)
        tl.angles[f0:f1, NECK, 0] += -0.25 * reach
    _note(tl, "idle", f0, f1, variant=variant)
    return state


# --- jumps and hops -----------------------------------------------------------------------------

def flight_time(height: float) -> float:
    """Seconds in the air of a jump whose pelvis rises ``height`` metres (ballistic)."""
    return 2.0 * np.sqrt(2.0 * height / GRAVITY)


def jump_duration(count: int = 1, height: float = 0.15, **_) -> float:
    """Seconds needed by ``count`` two-footed jumps of apex ``height``."""
    return count * (0.55 + 0.2 + flight_time(height) + 0.3 + 0.45) + 0.3


def jump(tl: Timeline, f0: int, f1: int, state: State, *, count: int = 1, height: float = 0.15,
         distance: float = 0.0, direction: float = 0.0, crouch: float = 0.18) -> State:
    """Two-footed jumps: crouch with the arms back, push off, fly ballistically (feet tucked),
    land and absorb, stand up.

    Args:
        count: number of jumps.
        height: pelvis rise above take-off, metres (flight time from gravity).
        distance: horizontal travel per jump, metres (0 jumps on the spot).
        direction: travel direction relative to the facing, radians (0 forwards).
        crouch: depth of the preparatory crouch, metres.
    """
    tl.hold(f0, f1, state)
    t = tl.time[f0:f1] - tl.time[f0]
    span = t[-1] if t.size > 1 else 0.0
    per = jump_duration(1, height) - 0.3
    start = max(0.15, 0.5 * (span - count * per))
    t_f = flight_time(height)
    v_up = GRAVITY * t_f / 2.0
    z_to = -0.015  # take-off with the legs at their reach (standing height is full extension)
    travel = to_world_xy(state.yaw, np.array([np.sin(direction), -np.cos(direction)]) * distance)
    v_h = 0.75 * distance / t_f
    z_keys, z_v, x_keys, x_v, times = [0.0], [0.0], [0.0], [0.0], [0.0]
    arm_t, arm_x, pitch_k = [0.0], [0.0], [0.0]
    flights = []
    tau = start
    feet_xy = state.foot_xy.copy()
    root_xy = state.root_xy.copy()
    for k in range(count):
        t_bottom, t_to = tau + 0.55, tau + 0.75
        t_land = t_to + t_f
        t_abs, t_up = t_land + 0.3, t_land + 0.75
        base = k * distance
        times += [tau, t_bottom, t_to, t_land, t_abs, t_up]
        z_keys += [0.0, -crouch, z_to, z_to, -0.6 * crouch, 0.0]
        z_v += [0.0, 0.0, v_up, -v_up, 0.0, 0.0]
        x_keys += [base, base - 0.04 * distance, base + 0.15 * distance, base + 0.9 * distance, distance * (k + 1),
                   distance * (k + 1)]
        x_v += [0.0, 0.0, v_h, v_h, 0.0, 0.0]
        arm_t += [tau, t_bottom, t_to, t_land, t_abs, t_up]
        arm_x += [0.0, 0.8, -1.1, -0.7, -0.3, 0.0]
        pitch_k += [0.0, 0.45 * crouch / 0.18, 0.05, 0.1, 0.3 * crouch / 0.18, 0.0]
        flights.append((t_to, t_land, feet_xy + travel * k, root_xy + travel * k))
        tau = t_up
    times, order = np.unique(np.asarray(times), return_index=True)
    z = hermite(t, times, np.asarray(z_keys)[order], np.asarray(z_v)[order])
    x = hermite(t, times, np.asarray(x_keys)[order], np.asarray(x_v)[order])
    unit = travel / distance if distance > 0 else np.zeros(2)
    tl.height[f0:f1] += z
    tl.root_xy[f0:f1] = state.root_xy + x[:, None] * unit
    tl.pitch[f0:f1] = tween(t, np.asarray(arm_t)[order], np.asarray(pitch_k)[order])
    arms = tween(t, np.asarray(arm_t)[order], np.asarray(arm_x)[order])
    for side in (LEFT, RIGHT):
        tl.angles[f0:f1, SHOULDER[side], 0] += arms
        tl.angles[f0:f1, SHOULDER[side], 1] -= 0.35 * np.maximum(-arms, 0.0)
        tl.angles[f0:f1, ELBOW[side], 2] -= 0.3 * np.abs(arms)
    tl.angles[f0:f1, NECK, 0] -= 0.5 * tl.pitch[f0:f1]
    # feet: planted, except in flight where they follow the pelvis, tucked
    for k, (t_to, t_land, fxy, _) in enumerate(flights):
        inside = (t > t_to) & (t < t_land)
        idx = np.nonzero(inside)[0] + f0
        s_fl = (t[inside] - t_to) / t_f
        lift = (tl.height[idx] - (rig().standing_height + z_to)) + min(0.6 * height, 0.15) * bump(s_fl)
        g = smoothstep((s_fl - 0.15) / 0.7)
        for side in (LEFT, RIGHT):
            tl.foot[side, idx, :2] = fxy[side] + g[:, None] * travel
            tl.foot[side, idx, 2] = np.maximum(lift, 0.0)
            tl.foot_pitch[side, idx] = 0.35 * bump(s_fl)
            tl.contact[side, idx] = False
        after = np.nonzero(t >= t_land)[0] + f0
        for side in (LEFT, RIGHT):
            tl.foot[side, after, :2] = fxy[side] + travel
    _note(tl, "jump", f0, f1, count=int(count), height=float(height), distance=float(distance),
          direction=float(direction))
    end_travel = travel * count
    return State(state.root_xy + end_travel, state.yaw, state.foot_xy + end_travel, state.foot_yaw.copy())


def hop_duration(count: int = 3, height: float = 0.07, **_) -> float:
    """Seconds needed by ``count`` one-legged hops of apex ``height``."""
    return 1.2 + count * (0.3 + 0.12 + flight_time(height) + 0.18) + 0.3


def hop(tl: Timeline, f0: int, f1: int, state: State, *, side: int = LEFT, count: int = 3, height: float = 0.07,
        distance: float = 0.0) -> State:
    """Hops on one leg (``side``): weight over that foot, the other foot lifted behind, a chain of
    small jumps (``distance`` metres forwards each), then the foot put down again."""
    tl.hold(f0, f1, state)
    t = tl.time[f0:f1] - tl.time[f0]
    span = t[-1] if t.size > 1 else 0.0
    free = 1 - side
    need = hop_duration(count, height) - 0.3
    start = max(0.1, 0.5 * (span - need))
    t_f = flight_time(height)
    v_up = GRAVITY * t_f / 2.0
    crouch = 0.07
    z_to = -0.02
    fwd = forward_vector(state.yaw)
    travel = fwd * distance
    # weight shift over the stance foot and back
    shift_in, lifted, t_hops = start + 0.35, start + 0.6, start + 0.65
    times, zk, zv, xk, xv = [0.0, t_hops], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]
    tau = t_hops
    flights = []
    for k in range(count):
        t_bottom, t_to = tau + 0.3, tau + 0.42
        t_land = t_to + t_f
        t_abs = t_land + 0.18
        times += [t_bottom, t_to, t_land, t_abs]
        zk += [-crouch, z_to, z_to, -0.7 * crouch]
        zv += [0.0, v_up, -v_up, 0.0]
        xk += [k * distance, k * distance + 0.1 * distance, k * distance + 0.85 * distance, (k + 1) * distance]
        xv += [0.0, 0.75 * distance / t_f, 0.75 * distance / t_f, 0.0]
        flights.append((t_to, t_land, k))
        tau = t_abs
    t_down = tau + 0.3
    times += [t_down]
    zk += [0.0]
    zv += [0.0]
    xk += [count * distance]
    xv += [0.0]
    t_end = t_down + 0.6
    z = hermite(t, times, zk, zv)
    x = hermite(t, times, xk, xv)
    stance_off = state.foot_xy[side] - state.root_xy
    over = ramp(t, start, shift_in) * (1.0 - ramp(t, t_down, t_end))
    lateral = np.dot(stance_off, left_vector(state.yaw)) * 0.8
    tl.root_xy[f0:f1] = state.root_xy + x[:, None] * fwd + (over * lateral)[:, None] * left_vector(state.yaw)
    tl.height[f0:f1] += z
    tl.roll[f0:f1] = over * 0.04 * (1.0 if side == RIGHT else -1.0)
    tl.pitch[f0:f1] = 0.1 * over
    # the stance foot: flights follow the travel
    for t_to, t_land, k in flights:
        inside = (t > t_to) & (t < t_land)
        idx = np.nonzero(inside)[0] + f0
        s_fl = (t[inside] - t_to) / t_f
        g = smoothstep((s_fl - 0.15) / 0.7)
        tl.foot[side, idx, :2] = state.foot_xy[side] + travel * (k + g[:, None])
        tl.foot[side, idx, 2] = np.maximum(tl.height[idx] - (rig().standing_height + z_to), 0.0)
        tl.foot_pitch[side, idx] = 0.3 * bump(s_fl)
        tl.contact[side, idx] = False
        after = np.nonzero(t >= t_land)[0] + f0
        tl.foot[side, after, :2] = state.foot_xy[side] + travel * (k + 1)
    # the free foot: lifted behind, carried along, put down next to the stance foot
    hold_up = ramp(t, start + 0.3, lifted) * (1.0 - ramp(t, t_down - 0.05, t_down + 0.4))
    lift_mask = (t > start + 0.3) & (t < t_down + 0.4)
    idx = np.nonzero(lift_mask)[0] + f0
    up = hold_up[lift_mask]
    # 12 cm behind its place, carried along with the hops, 25 cm up (moving with the pelvis)
    tl.foot[free, idx, :2] = state.foot_xy[free] + (x[lift_mask] - 0.12 * up)[:, None] * fwd
    lift_z = 0.25 + (tl.height[idx] - rig().standing_height)
    tl.foot[free, idx, 2] = np.maximum(up * lift_z, 0.0)
    tl.foot_pitch[free, idx] = 0.4 * up
    tl.contact[free, idx] = False
    end_idx = np.nonzero(t >= t_down + 0.4)[0] + f0
    tl.foot[free, end_idx, :2] = state.foot_xy[free] + travel * count
    for s in (LEFT, RIGHT):
        tl.angles[f0:f1, SHOULDER[s], 1] -= 0.45 * over  # arms out for balance
        tl.angles[f0:f1, ELBOW[s], 2] -= 0.4 * over
    _note(tl, "hop", f0, f1, side=int(side), count=int(count), height=float(height), distance=float(distance))
    end_travel = travel * count
    return State(state.root_xy + end_travel, state.yaw, state.foot_xy + end_travel, state.foot_yaw.copy())


# --- squats and kicks ---------------------------------------------------------------------------

def squat_duration(count: int = 2, tempo: float = 2.4, **_) -> float:
    """Seconds needed by ``count`` squats of ``tempo`` seconds each."""
    return count * tempo + 0.6


def squat(tl: Timeline, f0: int, f1: int, state: State, *, count: int = 2, depth: float = 0.3, tempo: float = 2.4,
          arms_forward: bool = True) -> State:
    """Squats: the pelvis goes down ``depth`` metres and back, hips back, torso forwards, heels down."""
    tl.hold(f0, f1, state)
    t = tl.time[f0:f1] - tl.time[f0]
    span = t[-1] if t.size > 1 else 0.0
    start = max(0.2, 0.5 * (span - count * tempo))
    keys, vals = [0.0], [0.0]
    for k in range(count):
        tau = start + k * tempo
        keys += [tau, tau + 0.42 * tempo, tau + 0.55 * tempo, tau + 0.95 * tempo]
        vals += [0.0, 1.0, 1.0, 0.0]
    down = tween(t, keys, vals)
    depth_frac = depth / 0.35
    tl.height[f0:f1] -= depth * down
    tl.root_xy[f0:f1] += (0.12 * depth_frac * down)[:, None] * -forward_vector(state.yaw)
    tl.pitch[f0:f1] = 0.45 * depth_frac * down
    tl.angles[f0:f1, NECK, 0] -= 0.5 * tl.pitch[f0:f1]
    if arms_forward:
        for s in (LEFT, RIGHT):
            tl.angles[f0:f1, SHOULDER[s], 0] -= 1.2 * down
            tl.angles[f0:f1, SHOULDER[s], 1] -= 0.2 * down
    _note(tl, "squat", f0, f1, count=int(count), depth=float(depth), tempo=float(tempo))
    return state


def kick_duration(count: int = 1, **_) -> float:
    """Seconds needed by ``count`` kicks."""
    return count * 2.0 + 0.4


def kick(tl: Timeline, f0: int, f1: int, state: State, *, side: int = RIGHT, count: int = 1, height: float = 0.6,
         reach: float = 0.6, alternate: bool = False) -> State:
    """Front kicks: weight over the other foot, the knee comes up (chamber), the leg snaps out to a
    point ``reach`` metres ahead at ``height`` metres, back to the chamber, the foot goes down
    where it was. ``alternate`` switches legs between kicks."""
    tl.hold(f0, f1, state)
    t = tl.time[f0:f1] - tl.time[f0]
    span = t[-1] if t.size > 1 else 0.0
    start = max(0.2, 0.5 * (span - kick_duration(count) + 0.4))
    fwd = forward_vector(state.yaw)
    up = np.array([0.0, 0.0, 1.0])
    over = np.zeros_like(t)
    for k in range(count):
        s = (side + k) % 2 if alternate else side
        other = 1 - s
        tau = start + 2.0 * k
        planted = np.array([*state.foot_xy[s], 0.0])
        f3 = np.array([*fwd, 0.0])
        keys = np.array([tau + 0.35, tau + 0.5, tau + 0.8, tau + 1.0, tau + 1.25, tau + 1.55, tau + 1.7])
        pts = np.stack([
            planted,
            planted + 0.04 * up + 0.02 * f3,
            planted + 0.3 * up + 0.15 * f3,
            planted + height * up + reach * f3,
            planted + 0.3 * up + 0.15 * f3,
            planted + 0.04 * up,
            planted,
        ])
        pitch = np.array([0.0, 0.0, 0.3, 0.6, 0.3, 0.0, 0.0])
        inside = (t > keys[0]) & (t < keys[-1])
        idx = np.nonzero(inside)[0] + f0
        tl.foot[s, idx] = tween(t[inside], keys, pts)
        tl.foot_pitch[s, idx] = tween(t[inside], keys, pitch)
        tl.contact[s, idx] = False
        # weight over the stance foot before the lift, back after the foot is down
        w = ramp(t, tau, tau + 0.35) * (1.0 - ramp(t, tau + 1.7, tau + 2.0))
        lateral = np.dot(state.foot_xy[other] - state.root_xy, left_vector(state.yaw)) * 0.8
        tl.root_xy[f0:f1] += (w * lateral)[:, None] * left_vector(state.yaw)
        ext = tween(t, keys, [0.0, 0.0, 0.4, 1.0, 0.4, 0.0, 0.0])
        tl.pitch[f0:f1] -= 0.2 * ext * height / 0.8
        tl.angles[f0:f1, SHOULDER[s], 0] += 0.5 * ext
        tl.angles[f0:f1, SHOULDER[other], 0] -= 0.4 * ext
        over = np.maximum(over, w)
    for s in (LEFT, RIGHT):
        tl.angles[f0:f1, SHOULDER[s], 1] -= 0.4 * over
        tl.angles[f0:f1, ELBOW[s], 2] -= 0.5 * over
    tl.angles[f0:f1, NECK, 0] -= 0.5 * tl.pitch[f0:f1]
    _note(tl, "kick", f0, f1, side=int(side), count=int(count), height=float(height), alternate=bool(alternate))
    return state


# --- arm gestures -------------------------------------------------------------------------------

GESTURES = ("wave", "throw", "punch", "reach")
REACH_TARGETS = {
    "forward": (np.array([0.0, -0.46, 0.02]), np.array([0.6, 0.2, -1.0])),
    "up": (np.array([0.05, -0.08, 0.47]), np.array([1.0, 0.3, 0.0])),
    "side": (np.array([0.44, -0.1, 0.05]), np.array([0.2, 0.3, -1.0])),
    "forward_up": (np.array([0.0, -0.33, 0.33]), np.array([0.8, 0.1, -0.6])),
    "down": (np.array([0.0, -0.35, -0.3]), np.array([0.6, 0.3, -1.0])),
}


def gesture_duration(kind: str, count: int = 1, **_) -> float:
    """Seconds needed by a gesture repeated ``count`` times."""
    per = {"wave": 3.0, "throw": 2.2, "punch": 0.55, "reach": 2.4}[kind]
    return 1.0 + per * count + (0.6 if kind == "punch" else 0.0)


def gesture(tl: Timeline, f0: int, f1: int, state: State, *, kind: str = "wave", side: int = RIGHT, count: int = 1,
            target: str = "forward", both: bool = False, speed: float = 1.0) -> State:
    """Arm gestures while standing.

    Args:
        kind: "wave" (hand raised beside the head, forearm swinging), "throw" (overhand: wind-up
            behind the head, fast release forwards, follow-through), "punch" (guard, then
            ``count`` straight punches, alternating arms when ``both``), "reach" (the hand to a
            point: one of ``REACH_TARGETS``, held, and back).
        side: the arm (LEFT or RIGHT); with ``both`` the other arm joins (waves, alternates
            punches, reaches too).
        count: repetitions (waves: wave cycles of ~3 s; punches).
        speed: tempo factor (> 1 faster).
    """
    tl.hold(f0, f1, state)
    t0 = tl.time[f0]
    t = tl.time[f0:f1] - t0
    span = t[-1] if t.size > 1 else 0.0
    need = gesture_duration(kind, count) / speed
    start = max(0.15, 0.5 * (span - need))
    sides = (side, 1 - side) if both else (side,)
    if kind == "wave":
        dur = 3.0 * count / speed
        for s in sides:
            sp = shoulder_point(s)
            w0, p0 = _neutral_arm_keys(s)
            high = sp + np.array([0.18, -0.02, 0.37])
            pole = np.array([1.0, 0.2, -0.6])
            keys = [start, start + 0.5, start + 0.5 + dur, start + 1.0 + dur]
            _arm_from_keys(tl, f0, f1, s, keys, [w0, high, high, w0], [p0, pole, pole, p0], t0)
            # the forearm swings side to side about the elbow while the hand is up
            freq = 2.0 * speed
            osc = np.sin(2 * np.pi * freq * (t - start - 0.5)) * envelope(t, start + 0.4, start + 0.6 + dur, 0.3)
            tl.angles[f0:f1, SHOULDER[s], 2] += 0.35 * osc
            tl.angles[f0:f1, ELBOW[s], 2] += 0.25 * osc
        tl.angles[f0:f1, NECK, 2] += 0.2 * (1 if side == LEFT else -1) * envelope(t, start, start + 1.0 + dur, 0.5)
    elif kind == "throw":
        for k in range(count):
            tau = start + 2.2 * k / speed
            s = side
            sp = shoulder_point(s)
            w0, p0 = _neutral_arm_keys(s)
            wind, p_wind = sp + np.array([0.25, 0.05, 0.22]), np.array([0.6, 0.6, -0.8])
            release, p_rel = sp + np.array([-0.02, -0.42, 0.22]), np.array([0.8, 0.0, -0.6])
            follow, p_fol = sp + np.array([-0.25, -0.3, -0.2]), np.array([0.5, 0.3, -1.0])
            keys = np.array([0.0, 0.7, 0.85, 1.03, 1.3, 2.0]) / speed + tau
            _arm_from_keys(tl, f0, f1, s, keys, [w0, wind, wind, release, follow, w0],
                           [p0, p_wind, p_wind, p_rel, p_fol, p0], t0)
            sign = 1.0 if s == LEFT else -1.0
            twist = tween(t, keys, [0.0, 0.45, 0.45, -0.2, -0.4, 0.0]) * sign
            _twist(tl, f0, f1, twist)
            _bend(tl, f0, f1, tween(t, keys, [0.0, -0.1, -0.1, 0.15, 0.3, 0.0]))
            other = 1 - s
            tl.angles[f0:f1, SHOULDER[other], 0] += tween(t, keys, [0.0, -0.7, -0.7, -0.2, 0.3, 0.0])
            tl.yaw[f0:f1] += 0.3 * twist
    elif kind == "punch":
        guard_in, guard_out = start + 0.5, start + 0.5 + 0.55 * count / speed
        for s in (LEFT, RIGHT):
            sp = shoulder_point(s)
            w0, p0 = _neutral_arm_keys(s)
            guard, p_guard = sp + np.array([-0.12, -0.22, 0.02]), np.array([0.5, 0.3, -1.0])
            out, p_out = sp + np.array([-0.1, -0.47, 0.0]), np.array([0.6, 0.2, -1.0])
            keys, wr, po = [start, guard_in], [w0, guard], [p0, p_guard]
            for k in range(count):
                hit_side = (side + k) % 2 if both else side
                if hit_side != s:
                    continue
                tau = guard_in + 0.55 * k / speed
                keys += [tau + 0.05, tau + 0.2 / speed, tau + 0.45 / speed]
                wr += [guard, out, guard]
                po += [p_guard, p_out, p_guard]
            keys += [guard_out + 0.1, guard_out + 0.6]
            wr += [guard, w0]
            po += [p_guard, p0]
            _arm_from_keys(tl, f0, f1, s, np.asarray(keys), wr, po, t0)
        for k in range(count):
            hit_side = (side + k) % 2 if both else side
            tau = guard_in + 0.55 * k / speed
            sign = 1.0 if hit_side == RIGHT else -1.0  # a right punch turns the chest to the left
            _twist(tl, f0, f1, 0.35 * sign * tween(t, [tau, tau + 0.2 / speed, tau + 0.5 / speed], [0, 1, 0]))
        tl.pitch[f0:f1] += 0.08 * envelope(t, start, guard_out + 0.6, 0.4)
    elif kind == "reach":
        wrist_rel, pole = REACH_TARGETS[target]
        for k, s in enumerate(sides):
            tau = start + k * 0.4
            sp = shoulder_point(s)
            w0, p0 = _neutral_arm_keys(s)
            goal = sp + wrist_rel
            keys = np.array([0.0, 0.8, 1.6, 2.4]) / speed + tau
            _arm_from_keys(tl, f0, f1, s, keys, [w0, goal, goal, w0], [p0, pole, pole, p0], t0)
        lean = {"down": 0.45, "forward": 0.15, "forward_up": 0.05}.get(target, 0.0)
        shape = tween(t, np.array([0.0, 0.8, 1.6, 2.4]) / speed + start, [0.0, 1.0, 1.0, 0.0])
        _bend(tl, f0, f1, lean * shape)
        tl.angles[f0:f1, NECK, 0] -= 0.3 * lean * shape
    else:
        raise ValueError(f"unknown gesture '{kind}' (known: {', '.join(GESTURES)})")
    _note(tl, "gesture", f0, f1, gesture=kind, side=int(side), count=int(count), both=bool(both), target=target)
    return state
