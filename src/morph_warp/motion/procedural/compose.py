"""Clip specs: what one procedural clip does, sampled from a seed, and the clip built from it.

A :class:`ClipSpec` is a category, a duration, a frame rate, a starting heading and a list of
segments ``{"kind", "seconds", "params"}`` (JSON-friendly), plus the caption. Sampling uses only the
given ``numpy.random.Generator`` and building is deterministic, so ``(seed, index)`` reproduces a
clip exactly, whichever process makes it.

Categories (``CATEGORIES``) and what they contain:

==========  ===========================================================================
walk        walking forwards at 0.6-1.3 m/s, straight, with a turn or along a curve
run         jogging/running at 2.0-3.2 m/s, straight, turning or curving
turn        turning on the spot (70-180 degrees), then standing or walking off
side_step   side steps (0.25-0.45 m/s) one way, maybe back the other way
back_step   walking backwards (0.35-0.8 m/s), maybe then forwards
stop_start  walking, stopping, then walking or running again
jump        1-3 two-footed jumps, on the spot or forwards
hop         2-5 hops on one leg, on the spot or forwards
squat       1-4 squats of 18-42 cm
kick        1-3 front kicks, one leg or alternating
wave        waving one or both hands
throw       1-3 overhand throws
punch       2-8 straight punches, one arm or alternating
reach       reaching forwards, up, sideways, up-forwards or down, one or both hands
dance       a stepping pattern and an arm pattern on a 85-135 bpm beat
idle        standing: still, looking around, shifting weight or stretching
==========  ===========================================================================
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from morph_warp.motion.motion import Motion
from morph_warp.motion.procedural import actions, dance, gait
from morph_warp.motion.procedural.build import build_motion
from morph_warp.motion.procedural.labels import label
from morph_warp.motion.procedural.timeline import LEFT, RIGHT, State, Timeline

CATEGORIES = ("walk", "run", "turn", "side_step", "back_step", "stop_start", "jump", "hop", "squat", "kick",
              "wave", "throw", "punch", "reach", "dance", "idle")
MIN_SECONDS = 4.0
GENERATOR = "morph_warp.motion.procedural"


@dataclass
class ClipSpec:
    """One procedural clip, before it is built.

    Attributes:
        category: one of ``CATEGORIES``.
        seconds: duration, seconds.
        fps: frame rate of the built motion, frames per second.
        yaw: starting heading, radians (0 faces -Y); the clip starts with the pelvis over (0, 0).
        segments: ``[{"kind": str, "seconds": float, "params": dict}, ...]`` in order; their
            seconds sum to ``seconds``.
        label: the text condition (caption).
        seed: the seed words the clip was sampled with (for the record).
    """

    category: str
    seconds: float
    fps: float
    yaw: float
    segments: list = field(default_factory=list)
    label: str = ""
    seed: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return asdict(self)


def _u(rng, lo, hi) -> float:
    return float(rng.uniform(lo, hi))


def _side(rng) -> int:
    return int(rng.integers(0, 2))


def _sign(rng) -> float:
    return 1.0 if rng.random() < 0.5 else -1.0


def _seg(segment_kind: str, seconds: float, /, **params) -> dict:
    return {"kind": segment_kind, "seconds": float(seconds), "params": params}


def _turn(rng, style: str, lo: float, hi: float, seconds: float) -> dict:
    """A turn of lo..hi radians (either way) with a window (fractions of the stepping time) long
    enough for the turn rate limit of ``gait``; large turns shrink to fit a short segment."""
    stepping = max(seconds - 0.8, 0.5)
    turn = _u(rng, lo, hi)
    turn = min(turn, 0.8 * stepping * gait.MAX_TURN_RATE[style] / gait.SMOOTHSTEP_PEAK)
    width = max(_u(rng, 0.2, 0.35), gait.turn_duration(turn, style) / stepping)
    a = _u(rng, 0.1, max(0.1, 0.9 - width))
    return {"turn": _sign(rng) * turn, "turn_window": [a, min(a + width, 1.0)]}


def _walk_params(rng, seconds: float, speed=None) -> dict:
    p = {"style": "walk", "speed": speed if speed is not None else _u(rng, 0.6, 1.3)}
    mode = rng.choice(["straight", "turn", "curve"], p=[0.35, 0.4, 0.25])
    if mode != "straight":
        p["speed"] = min(p["speed"], 1.15)  # the outer leg of a turn strides further
    if mode == "turn":
        p.update(_turn(rng, "walk", 0.5, 2.2, seconds))
    elif mode == "curve":
        p.update(curvature=_sign(rng) * _u(rng, 0.15, 0.7))
    return p


def _fit_count(duration_fn, available: float, count: int, **params) -> int:
    while count > 1 and duration_fn(count=count, **params) > available:
        count -= 1
    return count


def _action_clip(rng, seconds: float, kind: str, params: dict, duration_fn) -> list:
    """Lead standing, the action (its count fitted to the time), then idling."""
    lead = _u(rng, 0.3, 0.9)
    count = _fit_count(duration_fn, seconds - lead - 0.2, params.pop("count", 1), **params)
    need = min(duration_fn(count=count, **params) + 0.2, seconds - lead)
    tail = seconds - lead - need
    segs = [_seg("stand", lead), _seg(kind, need, count=count, **params)]
    if tail > 1e-6:
        segs.append(_seg("idle", tail, variant="still", seed=int(rng.integers(1 << 30))))
    return segs


def _segments(category: str, seconds: float, rng: np.random.Generator) -> list:
    d = seconds
    if category in ("walk", "run"):
        lead = _u(rng, 0.2, 0.8)
        tail = _u(rng, 0.0, 1.2) if rng.random() < 0.6 else 0.0
        if category == "walk":
            p = _walk_params(rng, d - lead - tail)
        else:
            p = {"style": "run", "speed": _u(rng, 2.0, 3.2)}
            mode = rng.choice(["straight", "turn", "curve"], p=[0.4, 0.4, 0.2])
            if mode == "turn":
                p.update(_turn(rng, "run", 0.4, 1.6, d - lead - tail))
            elif mode == "curve":
                p.update(curvature=_sign(rng) * _u(rng, 0.08, 0.3))
        segs = [_seg("stand", lead), _seg("locomotion", d - lead - tail, **p)]
        if tail > 0:
            segs.append(_seg("idle", tail, variant="still", seed=int(rng.integers(1 << 30))))
        return segs
    if category == "turn":
        lead, turn_s = _u(rng, 0.3, 1.0), min(_u(rng, 2.5, 4.0), d - 1.5)
        segs = [_seg("stand", lead), _seg("locomotion", turn_s, style="walk", speed=0.0,
                                          turn=_sign(rng) * _u(rng, 1.2, np.pi), turn_window=[0.0, 1.0])]
        rest = d - lead - turn_s
        if rng.random() < 0.5 and rest > 2.5:
            segs.append(_seg("locomotion", rest, style="walk", speed=_u(rng, 0.7, 1.2)))
        else:
            segs.append(_seg("idle", rest, variant=str(rng.choice(["still", "look_around"])),
                             seed=int(rng.integers(1 << 30))))
        return segs
    if category == "side_step":
        lead, first = _u(rng, 0.3, 0.8), min(_u(rng, 3.5, 5.0), d - 1.0)
        sign = _sign(rng)
        segs = [_seg("stand", lead), _seg("locomotion", first, style="walk", speed=_u(rng, 0.25, 0.45),
                                          direction=sign * np.pi / 2)]
        rest = d - lead - first
        if rng.random() < 0.5 and rest > 2.5:
            segs.append(_seg("locomotion", rest, style="walk", speed=_u(rng, 0.25, 0.45), direction=-sign * np.pi / 2))
        else:
            segs.append(_seg("idle", rest, variant="still", seed=int(rng.integers(1 << 30))))
        return segs
    if category == "back_step":
        lead, first = _u(rng, 0.3, 0.8), min(_u(rng, 3.5, 6.0), d - 1.0)
        segs = [_seg("stand", lead), _seg("locomotion", first, style="walk", speed=_u(rng, 0.35, 0.8), direction=np.pi)]
        rest = d - lead - first
        if rng.random() < 0.4 and rest > 2.5:
            segs.append(_seg("locomotion", rest, style="walk", speed=_u(rng, 0.7, 1.2)))
        else:
            segs.append(_seg("idle", rest, variant="still", seed=int(rng.integers(1 << 30))))
        return segs
    if category == "stop_start":
        first, pause = min(_u(rng, 3.0, 4.0), 0.4 * d), _u(rng, 0.8, 1.8)
        second = d - first - pause
        again = {"style": "run", "speed": _u(rng, 2.0, 2.8)} if rng.random() < 0.3 else _walk_params(rng, second)
        return [_seg("locomotion", first, style="walk", speed=_u(rng, 0.7, 1.3)), _seg("stand", pause),
                _seg("locomotion", second, **again)]
    if category == "jump":
        far = rng.random() < 0.5
        params = {"count": int(rng.integers(1, 4)), "height": _u(rng, 0.08, 0.25),
                  "distance": _u(rng, 0.25, 0.8) if far else 0.0, "crouch": _u(rng, 0.1, 0.22)}
        return _action_clip(rng, d, "jump", params, actions.jump_duration)
    if category == "hop":
        params = {"count": int(rng.integers(2, 6)), "side": _side(rng), "height": _u(rng, 0.05, 0.1),
                  "distance": _u(rng, 0.12, 0.3) if rng.random() < 0.5 else 0.0}
        return _action_clip(rng, d, "hop", params, actions.hop_duration)
    if category == "squat":
        params = {"count": int(rng.integers(1, 5)), "depth": _u(rng, 0.18, 0.42), "tempo": _u(rng, 1.8, 3.2),
                  "arms_forward": bool(rng.random() < 0.6)}
        return _action_clip(rng, d, "squat", params, actions.squat_duration)
    if category == "kick":
        params = {"count": int(rng.integers(1, 4)), "side": _side(rng), "height": _u(rng, 0.3, 0.85),
                  "reach": _u(rng, 0.45, 0.65), "alternate": bool(rng.random() < 0.3)}
        return _action_clip(rng, d, "kick", params, actions.kick_duration)
    if category in ("wave", "throw", "punch", "reach"):
        params = {"kind": category, "side": _side(rng), "speed": _u(rng, 0.8, 1.3)}
        if category == "wave":
            params.update(count=int(rng.integers(1, 3)), both=bool(rng.random() < 0.25))
        elif category == "throw":
            params.update(count=int(rng.integers(1, 4)))
        elif category == "punch":
            params.update(count=int(rng.integers(2, 9)), both=bool(rng.random() < 0.6))
        else:
            params.update(count=1, target=str(rng.choice(list(actions.REACH_TARGETS))), both=bool(rng.random() < 0.3))

        def duration(count, kind, speed, **_):
            return actions.gesture_duration(kind, count) / speed

        return _action_clip(rng, d, "gesture", params, duration)
    if category == "dance":
        lead = _u(rng, 0.2, 0.6)
        params = {"bpm": _u(rng, 85, 135), "steps": str(rng.choice(dance.STEP_PATTERNS)),
                  "arms": str(rng.choice(dance.ARM_PATTERNS)), "bounce": _u(rng, 0.015, 0.045),
                  "step_size": _u(rng, 0.15, 0.3), "turn": _sign(rng) * float(rng.choice([np.pi / 4, np.pi / 2]))}
        return [_seg("stand", lead), _seg("dance", d - lead, **params)]
    if category == "idle":
        return [_seg("idle", d, variant=str(rng.choice(actions.IDLE_VARIANTS)), seed=int(rng.integers(1 << 30)))]
    raise ValueError(f"unknown category '{category}' (known: {', '.join(CATEGORIES)})")


def sample_spec(rng: np.random.Generator, category: str, seconds: float = 10.0, fps: float = 30.0,
                seed: list | None = None) -> ClipSpec:
    """Sample a clip spec of one category.

    Args:
        rng: the random generator (all randomness of the clip comes from it).
        category: one of ``CATEGORIES``.
        seconds: clip duration, at least ``MIN_SECONDS``.
        fps: frame rate of the clip.
        seed: the seed words, recorded in the spec.
    """
    if category not in CATEGORIES:
        raise ValueError(f"unknown category '{category}' (known: {', '.join(CATEGORIES)})")
    if not seconds >= MIN_SECONDS:
        raise ValueError(f"procedural clips need at least {MIN_SECONDS} seconds, got {seconds}")
    yaw = _u(rng, -np.pi, np.pi)
    segments = _segments(category, float(seconds), rng)
    text = label(segments, rng)
    return ClipSpec(category, float(seconds), float(fps), yaw, segments, text, list(seed or []))


_SEGMENT_FUNCTIONS = {
    "locomotion": gait.locomotion,
    "idle": actions.idle,
    "jump": actions.jump,
    "hop": actions.hop,
    "squat": actions.squat,
    "kick": actions.kick,
    "gesture": actions.gesture,
    "dance": dance.dance,
}


def build_timeline(spec: ClipSpec) -> Timeline:
    """The filled timeline of a spec (segments run in order, each from the state the last left)."""
    frames = int(round(spec.seconds * spec.fps))
    tl = Timeline(frames, spec.fps)
    state = State.standing(np.zeros(2), spec.yaw)
    edges = np.round(np.cumsum([0.0] + [s["seconds"] for s in spec.segments]) * spec.fps).astype(int)
    edges[-1] = frames
    for seg, f0, f1 in zip(spec.segments, edges[:-1], edges[1:]):
        f0, f1 = int(min(f0, frames)), int(min(f1, frames))
        if f1 - f0 < 2:
            continue
        if seg["kind"] == "stand" or f1 - f0 < 8:
            state = gait.stand(tl, f0, f1, state)
            continue
        params = dict(seg["params"])
        if "turn_window" in params:
            params["turn_window"] = tuple(params["turn_window"])
        state = _SEGMENT_FUNCTIONS[seg["kind"]](tl, f0, f1, state, **params)
    return tl


def build_clip(spec: ClipSpec, name: str = "") -> Motion:
    """The planted, clean Motion of a spec: 24 joints, rotations, root translation, at ``spec.fps``.

    ``condition`` is the spec's label; ``source`` holds the generator, category, label, seed,
    segments and an empty ``artifacts`` list.
    """
    tl = build_timeline(spec)
    source = {"format": "procedural", "generator": GENERATOR, "category": spec.category, "label": spec.label,
              "seed": spec.seed, "segments": spec.segments, "artifacts": []}
    return build_motion(tl, name=name, condition=spec.label, source=source)


def clip_rng(seed: int, index: int) -> np.random.Generator:
    """The random generator of clip ``index`` of a set generated with ``seed``."""
    return np.random.default_rng([int(seed), int(index)])


def generate_clip(seed: int, index: int, categories=CATEGORIES, seconds: float = 10.0, fps: float = 30.0) -> Motion:
    """Clip ``index`` of the procedural set with ``seed``: its category drawn uniformly from
    ``categories``, its spec sampled, the clean motion built; named ``proc_<index:06d>``."""
    rng = clip_rng(seed, index)
    cats = tuple(categories)
    category = cats[int(rng.integers(len(cats)))]
    spec = sample_spec(rng, category, seconds, fps, seed=[int(seed), int(index)])
    return build_clip(spec, name=f"proc_{index:06d}")


__all__ = ["CATEGORIES", "ClipSpec", "build_clip", "build_timeline", "clip_rng", "generate_clip", "sample_spec",
           "LEFT", "RIGHT"]
