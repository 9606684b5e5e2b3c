"""Augmentation: mirroring, heading rotation, speed change by resampling, splicing with blends."""

import numpy as np
import pytest

from morph_warp.metrics import motion_metrics
from morph_warp.motion import quat
from morph_warp.motion.augment import change_speed, mirror, rotate_heading, splice, swap_sides
from morph_warp.motion.procedural import build_clip, clip_rng, sample_spec
from morph_warp.motion.skeleton import SMPL_MIRROR, smpl_skeleton
from morph_warp.sim.humanoid_asset import humanoid_spec
from morph_warp.motion.joint_coords import local_rotations_to_joint_q


def _clip(category: str, index: int, seconds: float = 5.0):
    spec = sample_spec(clip_rng(31, index), category, seconds, 30.0)
    return build_clip(spec, name=f"{category}{index}")


@pytest.fixture(scope="module")
def walk():
    return _clip("walk", 0)


@pytest.fixture(scope="module")
def kick():
    return _clip("kick", 1)


def _bones(joints):
    sk = smpl_skeleton()
    j = joints.astype(np.float64)
    return np.linalg.norm(j[:, 1:] - j[:, sk.parents[1 : j.shape[1]]], axis=-1)


def test_swap_sides():
    assert swap_sides("a person turns left, then kicks with the Right leg") == \
        "a person turns right, then kicks with the Left leg"
    assert swap_sides("walks in a circle clockwise") == "walks in a circle counterclockwise"


def test_mirror_reflects_and_swaps(kick):
    m = mirror(kick, replant_feet=False)
    # joints: reflected x and left/right exchanged, to within the skeleton's asymmetry (mm)
    reflected = kick.joints[:, list(SMPL_MIRROR)] * np.array([-1.0, 1.0, 1.0])
    assert np.abs(m.joints - reflected).max() < 0.02
    back = mirror(m, replant_feet=False)
    assert np.abs(back.joints - kick.joints).max() < 1e-5
    assert np.abs(back.rotations - kick.rotations).max() < 1e-6
    assert m.condition == swap_sides(kick.condition) and m.name == "kick1_mirror"
    assert m.source["augment"] == [{"op": "mirror"}]
    # mirrored clean clips stay clean and inside the joint limits
    planted = mirror(kick)
    out = motion_metrics(planted)
    assert out["penetrate_mm"] < 0.5 and out["skate_mm"] < 0.5 and out["float_mm"] < 0.5
    limits = humanoid_spec().hinge_limits[1:]
    hinges = local_rotations_to_joint_q(planted.rotations, planted.root_translation)[:, 7:].reshape(-1, 23, 3)
    assert np.all(hinges >= limits[None, :, :, 0] - 1e-4) and np.all(hinges <= limits[None, :, :, 1] + 1e-4)


def test_mirror_joint_only_clip(walk):
    j = walk.copy(rotations=None, root_translation=None, joints=walk.joints[:, :22])
    m = mirror(j)
    assert m.joint_count == 22 and m.rotations is None
    assert np.allclose(mirror(m).joints, j.joints)


def test_rotate_heading_turns_everything(walk):
    r = rotate_heading(walk, 0.7)
    assert np.allclose(r.joints[0, 0, :2], walk.joints[0, 0, :2], atol=1e-6)  # pivot: first root position
    assert np.allclose(_bones(r.joints), _bones(walk.joints), atol=1e-5)
    d0 = walk.root_translation[-1, :2] - walk.root_translation[0, :2]
    d1 = r.root_translation[-1, :2] - r.root_translation[0, :2]
    turn = np.arctan2(d1[1], d1[0]) - np.arctan2(d0[1], d0[0])
    assert np.angle(np.exp(1j * turn)) == pytest.approx(0.7, abs=1e-4)
    assert np.allclose(r.joints[:, :, 2], walk.joints[:, :, 2], atol=1e-6)
    full = rotate_heading(walk, 2 * np.pi)
    assert np.abs(full.joints - walk.joints).max() < 1e-5
    a, b = motion_metrics(walk), motion_metrics(r)
    for key in ("penetrate_mm", "float_mm", "skate_mm", "jitter"):
        assert b[key] == pytest.approx(a[key], rel=1e-3, abs=1e-3)


def test_rotate_heading_turns_the_root_of_a_joint_only_clip(walk):
    joint_only = walk.copy(rotations=None)  # joints and a root path, no rotations
    r = rotate_heading(joint_only, 0.7)
    assert r.rotations is None and r.root_translation is not None
    assert np.allclose(r.root_translation, rotate_heading(walk, 0.7).root_translation, atol=1e-9)


def test_change_speed_resamples(walk):
    fast = change_speed(walk, 2.0)
    slow = change_speed(walk, 0.5)
    assert fast.fps == slow.fps == walk.fps
    assert abs(fast.frame_count - walk.frame_count / 2) <= 1 and abs(slow.frame_count - 2 * walk.frame_count) <= 1
    # the same path, covered in half / twice the time
    for m in (fast, slow):
        assert np.abs(m.root_translation[-1, :2] - walk.root_translation[-1, :2]).max() < 0.02
        assert np.abs(_bones(m.joints) - _bones(walk.joints[:1])).max() < 2e-5
    v = [np.linalg.norm(np.diff(m.root_translation[:, :2], axis=0), axis=-1).sum() / m.duration for m in (walk, fast)]
    assert v[1] == pytest.approx(2.0 * v[0], rel=0.05)
    out = motion_metrics(fast)
    assert out["penetrate_mm"] < 0.5 and out["skate_mm"] < 0.5
    with pytest.raises(ValueError):
        change_speed(walk, 0.0)


def test_splice_blends_two_clips(walk, kick):
    n = 12
    s = splice(walk, kick, blend_frames=n)
    assert s.frame_count == walk.frame_count + kick.frame_count - n
    assert s.condition.startswith(walk.condition + ", and then ")
    assert s.source["augment"][-1] == {"op": "splice", "second": "kick1", "blend_frames": n}
    # no teleport at the seam: the root moves at most walking pace there
    step = np.linalg.norm(np.diff(s.root_translation[:, :2], axis=0), axis=-1)
    assert step.max() < 0.08
    # the second clip continues from where the first one stood, facing its way
    seam = walk.frame_count - n
    assert np.linalg.norm(s.root_translation[seam, :2] - walk.root_translation[seam, :2]) < 0.05
    f_walk = quat.rotate(walk.rotations[-1, 0].astype(np.float64), np.array([0.0, -1.0, 0.0]))[:2]
    f_after = quat.rotate(s.rotations[seam + n + 5, 0].astype(np.float64), np.array([0.0, -1.0, 0.0]))[:2]
    assert f_walk @ f_after / np.linalg.norm(f_walk) / np.linalg.norm(f_after) > 0.9
    out = motion_metrics(s)
    assert out["penetrate_mm"] < 0.5 and out["skate_mm"] < 0.5 and out["float_mm"] < 1.0
    assert np.abs(_bones(s.joints) - _bones(walk.joints[:1])).max() < 2e-5
    with pytest.raises(ValueError):
        splice(walk, kick, blend_frames=0)
    with pytest.raises(ValueError):
        splice(walk, kick.copy(rotations=None, root_translation=None))
