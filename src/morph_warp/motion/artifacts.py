"""Generator-like artifacts injected into clean motion, each switchable with a strength.

Every artifact returns a new Motion and appends ``{"name", "strength", "unit", ...details}`` to
``motion.source["artifacts"]``. :func:`apply_artifacts` applies several in the fixed order of
``ORDER`` (time base first, then pose, then the root's path, then heights, then bone lengths), so a
named set of artifacts always gives the same result. Frames: world Z-up metres, floor z = 0.

==============  ======  ========================================================================
name            unit    what it does
==============  ======  ========================================================================
fps_mismatch    ratio   the clip is resampled to ``fps / s`` and still labelled ``fps`` (s = 1.5:
                        20 fps data labelled 30, playing 1.5x fast; s < 1 plays slow)
lean            deg     the whole body tilts forwards by ``s`` degrees about the pelvis (about the
                        character's left axis; negative leans back)
jitter          rad     white noise on every local rotation (random axis, angle std ``s``) and on
                        the root (std ``0.1 s`` m); joint-only clips get joint noise of std ``0.1 s`` m
skate           m/s     the root slides an extra ``s`` m/s along the character's facing: the
                        root's speed no longer matches the steps, planted feet slide
root_jump       m       sudden jumps: at ``1 + duration / 5 s`` random frames the root is displaced
                        ``s`` metres horizontally (the displacement persists)
float           m       constant height offset ``+s`` (the body hovers)
sink            m       constant height offset ``-s`` (the body sinks into the floor)
drift           m       height offset growing linearly from 0 to ``s`` over the clip (+ rises,
                        - sinks)
bone_drift      ratio   every bone's length varies slowly over time, scale ``1 + s * n(t)`` with
                        ``n`` smooth noise of unit-ish amplitude; joints are rebuilt from the
                        root outwards and the rotations are dropped (they no longer fit the joints)
==============  ======  ========================================================================

Expected effect on ``morph_warp.metrics`` (tested): ``float`` of 0.1 m gives Float ~95-100 mm
(Float subtracts the 5 mm contact band); ``sink`` of 0.03 m gives Penetrate ~30 mm; ``drift`` of
s gives about half of ``|s|`` on Float or Penetrate; ``skate`` raises Skate by about
``1000 s / fps`` mm per frame where feet are planted; ``bone_drift`` raises the bone-length std;
``jitter`` and ``root_jump`` raise jitter; ``lean`` tilts the first frame (what Alg. 1 measures).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from morph_warp.motion import quat
from morph_warp.motion.kinematics import forward_kinematics
from morph_warp.motion.motion import Motion
from morph_warp.motion.resample import resample


@dataclass(frozen=True)
class ArtifactInfo:
    """One artifact: its unit, its default strength and the range :func:`random_artifacts` draws from."""

    unit: str
    default: float
    low: float
    high: float


ARTIFACTS = {
    "fps_mismatch": ArtifactInfo("ratio", 1.5, 0.67, 1.5),
    "lean": ArtifactInfo("deg", 12.0, 5.0, 20.0),
    "jitter": ArtifactInfo("rad", 0.03, 0.01, 0.05),
    "skate": ArtifactInfo("m/s", 0.3, 0.1, 0.5),
    "root_jump": ArtifactInfo("m", 0.2, 0.08, 0.4),
    "float": ArtifactInfo("m", 0.1, 0.03, 0.15),
    "sink": ArtifactInfo("m", 0.03, 0.01, 0.05),
    "drift": ArtifactInfo("m", 0.15, -0.2, 0.2),
    "bone_drift": ArtifactInfo("ratio", 0.05, 0.02, 0.08),
}
ORDER = ("fps_mismatch", "lean", "jitter", "skate", "root_jump", "float", "sink", "drift", "bone_drift")


def _record(motion: Motion, name: str, strength: float, **details) -> dict:
    source = dict(motion.source)
    source["artifacts"] = list(source.get("artifacts", [])) + [
        {"name": name, "strength": float(strength), "unit": ARTIFACTS[name].unit, **details}
    ]
    return source


def _shifted(motion: Motion, offset: np.ndarray, name: str, strength: float, **details) -> Motion:
    """The motion moved by a per-frame offset (T, 3) metres."""
    offset = np.asarray(offset, dtype=np.float64)
    root = None if motion.root_translation is None else motion.root_translation + offset
    return motion.copy(joints=motion.joints + offset[:, None], root_translation=root,
                       source=_record(motion, name, strength, **details))


def _facing(motion: Motion) -> np.ndarray:
    """(T, 2) unit horizontal facing direction per frame (from the root rotation, else the hips)."""
    if motion.rotations is not None:
        f = quat.rotate(motion.rotations[:, 0].astype(np.float64), np.array([0.0, -1.0, 0.0]))[:, :2]
    else:
        across = (motion.joints[:, 1] - motion.joints[:, 2]).astype(np.float64)  # left hip - right hip
        f = np.stack([across[:, 1], -across[:, 0]], axis=-1)
    n = np.linalg.norm(f, axis=-1, keepdims=True)
    return np.where(n > 1e-9, f / np.maximum(n, 1e-9), np.array([0.0, -1.0]))


def float_offset(motion: Motion, strength: float) -> Motion:
    """The body raised by ``strength`` metres in every frame."""
    return _shifted(motion, np.tile([0.0, 0.0, float(strength)], (motion.frame_count, 1)), "float", strength)


def sink(motion: Motion, strength: float) -> Motion:
    """The body lowered by ``strength`` metres in every frame."""
    return _shifted(motion, np.tile([0.0, 0.0, -float(strength)], (motion.frame_count, 1)), "sink", strength)


def drift(motion: Motion, strength: float) -> Motion:
    """A height offset growing linearly from 0 (first frame) to ``strength`` metres (last frame)."""
    ramp = np.linspace(0.0, float(strength), motion.frame_count)
    offset = np.zeros((motion.frame_count, 3))
    offset[:, 2] = ramp
    return _shifted(motion, offset, "drift", strength)


def skate(motion: Motion, strength: float) -> Motion:
    """The root slides an extra ``strength`` m/s along the character's facing (cumulative)."""
    step = _facing(motion) * (float(strength) / motion.fps)
    offset = np.zeros((motion.frame_count, 3))
    offset[1:, :2] = np.cumsum(step[:-1], axis=0)
    return _shifted(motion, offset, "skate", strength)


def root_jump(motion: Motion, strength: float, rng: np.random.Generator) -> Motion:
    """Sudden horizontal root displacements of ``strength`` metres at random frames (persisting)."""
    t = motion.frame_count
    count = 1 + int(motion.duration // 5.0)
    frames = np.sort(rng.choice(np.arange(max(1, t // 10), max(2, t - t // 10)), size=min(count, max(1, t - 2)),
                                replace=False))
    angles = rng.uniform(0.0, 2 * np.pi, size=frames.shape[0])
    offset = np.zeros((t, 3))
    for f, a in zip(frames, angles):
        offset[f:, :2] += float(strength) * np.array([np.cos(a), np.sin(a)])
    return _shifted(motion, offset, "root_jump", strength, frames=[int(f) for f in frames])


def lean(motion: Motion, strength_deg: float) -> Motion:
    """The whole body tilted forwards by ``strength_deg`` degrees about the root, every frame."""
    facing = _facing(motion)
    left = np.stack([-facing[:, 1], facing[:, 0], np.zeros(motion.frame_count)], axis=-1)  # facing turned +90 deg
    # a positive rotation about the left axis tips the top forwards (towards the facing)
    q = quat.from_axis_angle(left * np.deg2rad(float(strength_deg)))
    root = (motion.root_translation if motion.root_translation is not None else motion.joints[:, 0]).astype(np.float64)
    joints = root[:, None] + quat.rotate(q[:, None], motion.joints.astype(np.float64) - root[:, None])
    rotations = None
    if motion.rotations is not None:
        rotations = motion.rotations.astype(np.float64).copy()
        rotations[:, 0] = quat.multiply(q, rotations[:, 0])
    return motion.copy(joints=joints, rotations=rotations, source=_record(motion, "lean", strength_deg))


def jitter(motion: Motion, strength: float, rng: np.random.Generator) -> Motion:
    """White noise on the pose: local rotations (random axes, angle std ``strength`` rad) and the
    root (std ``0.1 * strength`` m), joints rebuilt by FK; joint-only motions get joint-position
    noise of std ``0.1 * strength`` metres."""
    s = float(strength)
    if motion.rotations is None:
        joints = motion.joints + rng.normal(0.0, 0.1 * s, size=motion.joints.shape)
        return motion.copy(joints=joints, source=_record(motion, "jitter", s))
    noise = quat.from_axis_angle(rng.normal(0.0, s / np.sqrt(3.0), size=motion.rotations.shape[:-1] + (3,)))
    rotations = quat.multiply(motion.rotations.astype(np.float64), noise)
    root = motion.root_translation + rng.normal(0.0, 0.1 * s, size=motion.root_translation.shape)
    _, joints = forward_kinematics(rotations, root, motion.skeleton)
    return motion.copy(joints=joints[:, : motion.joint_count], rotations=rotations, root_translation=root,
                       source=_record(motion, "jitter", s))


def bone_drift(motion: Motion, strength: float, rng: np.random.Generator) -> Motion:
    """Bone lengths that change slowly over time (scale ``1 + strength * n(t)`` per bone, smooth
    noise ``n`` around 0.3 Hz); joints rebuilt from the root outwards; rotations dropped."""
    parents = motion.skeleton.parents[: motion.joint_count]
    x = motion.joints.astype(np.float64)
    t = np.arange(motion.frame_count) / motion.fps
    j = motion.joint_count
    noise = np.zeros((motion.frame_count, j))
    for _ in range(3):
        f = rng.uniform(0.15, 0.5, size=j)
        noise += np.sin(2 * np.pi * f * t[:, None] + rng.uniform(0, 2 * np.pi, size=j)) / 1.7
    scale = 1.0 + float(strength) * noise
    out = x.copy()
    for k in range(1, j):
        p = parents[k]
        out[:, k] = out[:, p] + (x[:, k] - x[:, p]) * scale[:, k : k + 1]
    return motion.copy(joints=out, rotations=None, root_translation=None,
                       source=_record(motion, "bone_drift", strength))


def fps_mismatch(motion: Motion, strength: float) -> Motion:
    """The clip resampled to ``fps / strength`` frames per second but still labelled ``fps``."""
    s = float(strength)
    if not s > 0:
        raise ValueError(f"fps_mismatch strength must be > 0, got {s}")
    true_fps = motion.fps / s
    out = resample(motion, true_fps)
    if out.rotations is not None:  # joints from the slerped rotations keep the bone lengths exact
        _, joints = forward_kinematics(out.rotations, out.root_translation, out.skeleton)
        out = out.copy(joints=joints[:, : out.joint_count])
    source = _record(motion, "fps_mismatch", s, true_fps=float(true_fps), labelled_fps=float(motion.fps))
    return out.copy(fps=motion.fps, source=source)


def apply_artifacts(motion: Motion, artifacts: dict, rng: np.random.Generator) -> Motion:
    """Apply the named artifacts in ``ORDER``.

    Args:
        motion: the clean clip.
        artifacts: ``{name: strength}`` (names from ``ARTIFACTS``; units in the module table).
        rng: random generator for the artifacts that draw noise or frames.

    Returns:
        A new Motion; ``source["artifacts"]`` lists what was applied, in order.
    """
    unknown = set(artifacts) - set(ARTIFACTS)
    if unknown:
        raise ValueError(f"unknown artifact(s) {', '.join(sorted(unknown))} (known: {', '.join(ORDER)})")
    out = motion.copy(source={**motion.source, "artifacts": list(motion.source.get("artifacts", []))})
    for name in ORDER:
        if name not in artifacts:
            continue
        s = float(artifacts[name])
        if name in ("jitter", "root_jump", "bone_drift"):
            out = _FUNCTIONS[name](out, s, rng)
        else:
            out = _FUNCTIONS[name](out, s)
    return out


def random_artifacts(rng: np.random.Generator, clean_share: float = 0.2, probability: float = 0.35) -> dict:
    """A random mix like a generator's output: with ``clean_share`` none; otherwise each artifact is
    present with ``probability`` (float and sink exclusive), strength uniform in its range, at least one.
    ``fps_mismatch`` is drawn as 1.5 (20 fps labelled 30) or 1/1.5."""
    if rng.random() < clean_share:
        return {}
    chosen = {}
    for name in ORDER:
        if rng.random() < probability:
            info = ARTIFACTS[name]
            if name == "fps_mismatch":
                chosen[name] = float(rng.choice([1.5, 1.0 / 1.5]))
            else:
                chosen[name] = float(rng.uniform(info.low, info.high))
    if "float" in chosen and "sink" in chosen:
        del chosen["sink" if rng.random() < 0.5 else "float"]
    if not chosen:
        name = ORDER[int(rng.integers(len(ORDER)))]
        info = ARTIFACTS[name]
        chosen[name] = info.default
    return chosen


def parse_artifacts(items) -> dict:
    """``["float=0.1", "skate"]`` -> ``{"float": 0.1, "skate": 0.3}`` (a bare name takes its default).

    Raises:
        ValueError: unknown name or a strength that is not a number.
    """
    out = {}
    for item in items:
        name, _, value = str(item).partition("=")
        name = name.strip()
        if name not in ARTIFACTS:
            raise ValueError(f"unknown artifact '{name}' (known: {', '.join(ORDER)})")
        try:
            out[name] = float(value) if value else ARTIFACTS[name].default
        except ValueError:
            raise ValueError(f"artifact strength '{value}' for '{name}' is not a number") from None
        if not np.isfinite(out[name]):
            raise ValueError(f"artifact strength for '{name}' must be finite")
    return out


_FUNCTIONS = {
    "fps_mismatch": fps_mismatch,
    "lean": lean,
    "jitter": jitter,
    "skate": skate,
    "root_jump": root_jump,
    "float": float_offset,
    "sink": sink,
    "drift": drift,
    "bone_drift": bone_drift,
}
