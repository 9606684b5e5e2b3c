"""The procedural motion source: plausibility of clean clips (floor, feet, limits, bones), variety,
determinism, labels, the IK it is built on, and ``morph-warp generate``."""

import json

import numpy as np
import pytest

from morph_warp.cli.main import main
from morph_warp.metrics import motion_metrics
from morph_warp.motion import quat
from morph_warp.motion.body_shapes import smpl_body_shapes
from morph_warp.motion.formats import read_motions
from morph_warp.motion.kinematics import forward_kinematics, pose_bodies
from morph_warp.motion.procedural import CATEGORIES, build_timeline, clip_rng, generate_clip, sample_spec
from morph_warp.motion.procedural.actions import REACH_TARGETS
from morph_warp.motion.procedural.arms import arm_angles, shoulder_point
from morph_warp.motion.procedural.build import build_motion
from morph_warp.motion.procedural.ik import hinge_rotate, two_bone_ik
from morph_warp.motion.procedural.planting import foot_points, lock_feet
from morph_warp.motion.procedural.rig import (
    ELBOW,
    NEUTRAL,
    SHOULDER,
    SIDE_SIGN,
    SPINE3,
    WRIST,
    angles_to_rotations,
    clamp_angles,
    rig,
    rotations_to_angles,
)
from morph_warp.motion.skeleton import smpl_skeleton
from morph_warp.motion.surface import lowest_height
from morph_warp.sim.humanoid_asset import humanoid_spec
from morph_warp.motion.joint_coords import local_rotations_to_joint_q

# categories whose clips have flight phases (both feet off the floor), where Float is legitimately > 0
FLIGHT = ("run", "jump", "hop", "stop_start")


@pytest.fixture(scope="module")
def clips():
    """Two clean 8-second clips of every category, with their timelines (contacts)."""
    out = {}
    for k, category in enumerate(CATEGORIES):
        out[category] = []
        for i in range(2):
            spec = sample_spec(clip_rng(11, 1000 * k + i), category, 8.0, 30.0)
            tl = build_timeline(spec)
            motion = build_motion(tl, condition=spec.label, source={"category": category})
            out[category].append((spec, tl, motion))
    return out


@pytest.fixture(scope="module")
def metrics(clips):
    return {c: [motion_metrics(m) for _, _, m in items] for c, items in clips.items()}


@pytest.mark.parametrize("category", CATEGORIES)
def test_clean_clips_score_like_real_data(category, metrics):
    for m in metrics[category]:
        assert m["penetrate_mm"] < 0.5
        assert m["skate_mm"] < 0.5
        assert m["bone_std_mm"] < 1e-3
        assert m["ik_residual_mm"] < 1e-2
        # feet on the floor; only jumps, hops and running leave it (flight phases)
        assert m["float_mm"] < (60.0 if category in FLIGHT else 0.5)


def test_lowest_point_on_floor_whenever_a_foot_is_planted(clips):
    shapes = smpl_body_shapes()
    for items in clips.values():
        for _, tl, motion in items:
            h = lowest_height(shapes, pose_bodies(motion))
            planted = np.any(tl.contact, axis=0)
            assert np.all(np.abs(h[planted]) < 1e-4)
            assert np.all(h > -1e-4)


def test_planted_feet_do_not_slide(clips):
    for items in clips.values():
        for _, tl, motion in items:
            p = foot_points(motion.joints.astype(np.float64))
            for s in (0, 1):
                both = tl.contact[s, 1:] & tl.contact[s, :-1]
                step = np.linalg.norm(np.diff(p[:, s, :2], axis=0), axis=-1)[both]
                assert step.size == 0 or step.max() < 0.006  # metres per frame, only where a joint limit bites
                assert step.size == 0 or step.mean() < 2e-4


def test_bone_lengths_exact_and_joint_limits_respected(clips):
    sk = smpl_skeleton()
    rest = sk.bone_lengths()[1:]
    limits = humanoid_spec().hinge_limits[1:]  # (23, 3, 2) in hinge order
    for items in clips.values():
        for _, _, motion in items:
            j = motion.joints.astype(np.float64)
            bones = np.linalg.norm(j[:, 1:] - j[:, sk.parents[1:]], axis=-1)
            assert np.abs(bones - rest).max() < 2e-5
            q = local_rotations_to_joint_q(motion.rotations, motion.root_translation)
            hinges = q[:, 7:].reshape(-1, 23, 3)
            assert np.all(hinges >= limits[None, :, :, 0] - 1e-4)
            assert np.all(hinges <= limits[None, :, :, 1] + 1e-4)


def test_clip_is_deterministic_and_indices_differ():
    a = generate_clip(5, 7, seconds=5.0)
    b = generate_clip(5, 7, seconds=5.0)
    c = generate_clip(5, 8, seconds=5.0)
    assert np.array_equal(a.joints, b.joints) and a.condition == b.condition
    assert a.name == "proc_000007" and a.fps == 30.0 and a.frame_count == 150
    assert not np.array_equal(a.joints, c.joints) if a.frame_count == c.frame_count else True
    assert a.source["category"] in CATEGORIES and a.source["seed"] == [5, 7]


def test_set_is_varied():
    clips = [generate_clip(0, i, seconds=6.0) for i in range(40)]
    assert len({c.source["category"] for c in clips}) >= 12
    assert len({c.condition for c in clips}) >= 30
    speeds = {}
    for c in clips:
        v = np.linalg.norm(np.diff(c.root_translation[:, :2], axis=0), axis=-1).mean() * c.fps
        speeds.setdefault(c.source["category"], []).append(v)
    if "run" in speeds and "walk" in speeds:
        assert min(speeds["run"]) > max(speeds["walk"])
    for cat in ("idle", "squat", "wave", "punch", "reach", "throw"):
        for v in speeds.get(cat, []):
            assert v < 0.1


def test_labels_follow_the_clip(clips):
    words = {"walk": ("walk", "stroll"), "run": ("run", "jog", "sprint"), "side_step": ("side", "shuffles"),
             "back_step": ("backwards",), "jump": ("jump", "leap"), "hop": ("hop",), "squat": ("squat",),
             "kick": ("kick",), "wave": ("wave",), "throw": ("throw",), "punch": ("punch", "box"),
             "reach": ("reach",), "dance": ("dance",), "turn": ("turn",), "stop_start": ("stops",)}
    for category, options in words.items():
        for spec, _, _ in clips[category]:
            assert any(w in spec.label for w in options), (category, spec.label)
            assert spec.label.split()[0] in ("a", "someone", "the")


def test_two_bone_ik_reaches_reachable_targets():
    r = rig()
    o = r.offsets
    rng = np.random.default_rng(0)
    target = rng.normal(size=(500, 3)) * 0.25 + np.array([0.0, -0.1, -0.55])
    axis = np.tile([1.0, 0.0, 0.0], (500, 1))
    rot, theta = two_bone_ik(np.zeros((500, 3)), target, o[4], o[7], np.array([1.0, 0.0, 0.0]), 1.0, axis,
                             r.leg_reach[0], (-0.1, 2.7))
    end = quat.rotate(rot, o[4] + hinge_rotate(np.array([1.0, 0.0, 0.0]), theta, o[7]))
    d = np.linalg.norm(target, axis=-1)
    ok = (d < r.leg_reach[0] - 1e-3) & (d > 0.3)
    assert ok.sum() > 200
    assert np.abs(end - target)[ok].max() < 1e-9
    # the knee axis points where it was asked to, across the hip-to-ankle line (parts perpendicular to it)
    dirs = target / d[:, None]

    def across(v):
        v = v - np.sum(v * dirs, -1, keepdims=True) * dirs
        return v / np.linalg.norm(v, axis=-1, keepdims=True)

    knee_axis = quat.rotate(rot, np.array([1.0, 0.0, 0.0]))
    assert np.abs(across(knee_axis) - across(axis))[ok].max() < 1e-9


def test_arm_gesture_targets_are_reached():
    """Every reach target (and the neutral pose) is reached by the arm IK within the joint limits."""
    r = rig()
    for side in (0, 1):
        sp = shoulder_point(side)
        goals = [(sp + rel, pole) for rel, pole in REACH_TARGETS.values()]
        for goal, pole in goals:
            sh, el = arm_angles(side, goal[None], pole[None])
            ang = np.broadcast_to(NEUTRAL, (1, 24, 3)).copy()
            ang[:, SHOULDER[side]], ang[:, ELBOW[side]] = sh, el
            g, p = forward_kinematics(angles_to_rotations(clamp_angles(ang * SIDE_SIGN)), np.zeros((1, 3)))
            wrist = quat.rotate(quat.conjugate(g[0, SPINE3]), p[0, WRIST[side]] - p[0, SPINE3])
            if side == 1:
                wrist = wrist * np.array([-1.0, 1.0, 1.0])
            assert np.linalg.norm(wrist - goal) < 0.01, (side, goal)
    assert r.standing_height > 0.9


def test_angles_round_trip_in_hinge_order():
    a = np.random.default_rng(1).uniform(-1.2, 1.2, size=(20, 24, 3))
    back = rotations_to_angles(angles_to_rotations(a), np.arange(24))
    assert np.abs(back - a).max() < 1e-9


def test_lock_feet_keeps_a_planted_foot_still():
    t = 20
    root = np.zeros((t, 3))
    root[:, 0] = np.linspace(0, 1, t)  # the root moves 1 m
    rel = np.zeros((t, 1, 3))
    rel[:, 0, 0] = -np.linspace(0, 0.5, t)  # the foot moves back relative to it only 0.5 m
    points = root[:, None] + rel
    contact = np.ones((t, 1), dtype=bool)
    fixed = lock_feet(root, points, contact)
    foot = fixed[:, None] + rel
    assert np.abs(foot[:, 0, :2] - foot[0, 0, :2]).max() < 1e-12
    free = lock_feet(root, points, np.zeros((t, 1), dtype=bool))
    assert np.allclose(free, root)


def test_generate_cli_writes_clips_and_manifest(tmp_path, capsys):
    out = tmp_path / "set"
    assert main(["generate", "--out", str(out), "--count", "4", "--seed", "2", "--seconds", "5",
                 "--labels", "walk", "jump", "--artifacts", "float=0.1"]) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["count"] == 4 and len(manifest["clips"]) == 4 and manifest["fps"] == 30.0
    for entry in manifest["clips"]:
        assert entry["category"] in ("walk", "jump")
        assert entry["artifacts"] == [{"name": "float", "strength": 0.1, "unit": "m"}]
        (clip,) = read_motions(out / entry["file"])
        assert clip.condition == entry["label"] and clip.frame_count == entry["frames"] == 150
        assert clip.rotations is not None
        assert clip.source["stored"]["artifacts"][0]["name"] == "float"
    assert "wrote 4 clips" in capsys.readouterr().out
    # a set is not overwritten silently; bad settings exit 2
    assert main(["generate", "--out", str(out), "--count", "1"]) == 2
    assert main(["generate", "--out", str(tmp_path / "b"), "--count", "1", "--artifacts", "wobble"]) == 2
    assert main(["generate", "--out", str(tmp_path / "b"), "--count", "1", "--labels", "swim"]) == 2
    assert main(["generate", "--out", str(tmp_path / "b"), "--count", "1", "--format", "humanml3d", "--fps", "30"]) == 2
    # morph-warp eval reads the set and sees the 10 cm float
    assert main(["eval", str(out / "clips"), "--json", str(tmp_path / "m.json")]) == 0
    assert json.loads((tmp_path / "m.json").read_text())["mean"]["float_mm"] > 90.0


def test_generate_cli_humanml3d_and_workers_agree(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    args = ["--count", "3", "--seed", "4", "--seconds", "4", "--format", "humanml3d", "--artifacts", "random"]
    assert main(["generate", "--out", str(a), *args]) == 0
    assert main(["generate", "--out", str(b), "--workers", "2", *args]) == 0
    ma = json.loads((a / "manifest.json").read_text())
    mb = json.loads((b / "manifest.json").read_text())
    assert ma["clips"] == mb["clips"]
    # HumanML3D's layout, as refine --humanml3d writes it
    names = [e["name"] for e in ma["clips"]]
    assert (a / "all.txt").read_text().split() == names
    assert sorted(p.name for p in (a / "new_joints").iterdir()) == [f"{n}.npy" for n in names]
    assert [e["file"] for e in ma["clips"]] == [f"new_joints/{n}.npy" for n in names]
    for entry in ma["clips"]:
        ja, jb = np.load(a / entry["file"]), np.load(b / entry["file"])
        assert ja.dtype == np.float32 and ja.shape[1:] == (22, 3) and np.array_equal(ja, jb)
        line = (a / entry["text"]).read_text().strip()
        caption, tokens, start, end = line.split("#")
        assert caption == entry["label"] and tokens.split()[0].endswith("/OTHER") and (start, end) == ("0.0", "0.0")
        (clip,) = read_motions(a / entry["file"])
        assert clip.fps == 20.0
