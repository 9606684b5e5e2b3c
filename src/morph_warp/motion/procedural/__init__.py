"""Procedural noisy-motion source: varied, kinematically plausible human motion on the SMPL skeleton.

Clips are planned as pelvis, foot and upper-body curves (``timeline``), made into local joint
rotations inside the humanoid's joint limits (leg and arm two-bone IK, ``build``), then planted:
stance feet locked, the lowest body point on the floor (``planting``). Joints come from forward
kinematics, so bone lengths are exact. ``compose`` samples what a clip does from a seed (16
categories: locomotion, jumps, hops, squats, kicks, gestures, dance, idle) and ``labels`` writes its
text condition. Generator-like artifacts are added separately (``morph_warp.motion.artifacts``).

    from morph_warp.motion.procedural import generate_clip
    motion = generate_clip(seed=0, index=3, seconds=10.0, fps=30.0)
    motion.condition   # e.g. "a person walks forward quickly and turns left"
"""

from morph_warp.motion.procedural.compose import (
    CATEGORIES,
    MIN_SECONDS,
    ClipSpec,
    build_clip,
    build_timeline,
    clip_rng,
    generate_clip,
    sample_spec,
)
from morph_warp.motion.procedural.planting import detect_contacts, floor_offsets, foot_points, lock_feet

__all__ = [
    "CATEGORIES",
    "MIN_SECONDS",
    "ClipSpec",
    "build_clip",
    "build_timeline",
    "clip_rng",
    "detect_contacts",
    "floor_offsets",
    "foot_points",
    "generate_clip",
    "lock_feet",
    "sample_spec",
]
