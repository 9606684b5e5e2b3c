"""Artifact injection: each artifact's measured effect on the metrics, its record in the clip's
metadata, and the order, parsing and random mixes."""

import numpy as np
import pytest

from morph_warp.metrics import motion_metrics
from morph_warp.motion import quat
from morph_warp.motion.artifacts import (
    ARTIFACTS,
    ORDER,
    apply_artifacts,
    parse_artifacts,
    random_artifacts,
)
from morph_warp.motion.formats import read_motions, write_motions
from morph_warp.motion.preprocess import first_frame_tilt
from morph_warp.motion.procedural import build_clip, clip_rng, sample_spec


def _clip(category: str, index: int = 0):
    return build_clip(sample_spec(clip_rng(21, index), category, 6.0, 30.0), name=f"{category}{index}")


@pytest.fixture(scope="module")
def walk():
    return _clip("walk")


@pytest.fixture(scope="module")
def idle():
    return _clip("idle", 1)


@pytest.fixture(scope="module")
def clean(walk, idle):
    return {"walk": motion_metrics(walk), "idle": motion_metrics(idle)}


def _apply(motion, **artifacts):
    return apply_artifacts(motion, artifacts, np.random.default_rng(0))


def test_float_offset_of_10cm_gives_float_about_100mm(walk, idle):
    for m in (walk, idle):
        out = motion_metrics(_apply(m, float=0.10))
        assert out["float_mm"] == pytest.approx(95.0, abs=1.0)  # 100 mm minus the 5 mm contact band
        assert out["penetrate_mm"] == 0.0


def test_sink_of_3cm_gives_penetrate_about_30mm(walk, idle):
    for m in (walk, idle):
        out = motion_metrics(_apply(m, sink=0.03))
        assert out["penetrate_mm"] == pytest.approx(30.0, abs=0.5)
        assert out["float_mm"] == 0.0


def test_drift_rises_linearly(idle):
    out = _apply(idle, drift=0.2)
    z = out.root_translation[:, 2] - idle.root_translation[:, 2]
    assert z[0] == pytest.approx(0.0, abs=1e-6) and z[-1] == pytest.approx(0.2, abs=1e-6)
    assert motion_metrics(out)["float_mm"] == pytest.approx(95.0, abs=3.0)  # mean of 0..200 mm minus 5
    assert motion_metrics(_apply(idle, drift=-0.2))["penetrate_mm"] == pytest.approx(100.0, abs=2.0)


def test_skate_slides_planted_feet(walk, idle, clean):
    out = motion_metrics(_apply(idle, skate=0.3))
    assert out["skate_mm"] == pytest.approx(1000.0 * 0.3 / 30.0, rel=0.05)  # both feet planted throughout
    assert clean["idle"]["skate_mm"] < 0.05
    assert motion_metrics(_apply(walk, skate=0.3))["skate_mm"] > clean["walk"]["skate_mm"] + 5.0


def test_bone_drift_raises_bone_std(walk, clean):
    noisy = _apply(walk, bone_drift=0.05)
    out = motion_metrics(noisy)
    assert clean["walk"]["bone_std_mm"] < 1e-3
    assert out["bone_std_mm"] > 4.0
    assert noisy.rotations is None and noisy.root_translation is None
    assert np.allclose(noisy.joints[:, 0], walk.joints[:, 0])  # the root stays where it was


def test_jitter_raises_jitter(walk, idle, clean):
    for name, m in (("walk", walk), ("idle", idle)):
        out = motion_metrics(_apply(m, jitter=0.03))
        assert out["jitter"] > 5.0 * clean[name]["jitter"]
        assert out["bone_std_mm"] < 1e-3  # noise on rotations keeps the bones


def test_root_jumps_are_sudden_steps(idle, clean):
    noisy = _apply(idle, root_jump=0.25)
    record = noisy.source["artifacts"][-1]
    assert record["name"] == "root_jump" and len(record["frames"]) == 2  # 1 + 6 s // 5 s
    step = np.linalg.norm(np.diff(noisy.root_translation[:, :2] - idle.root_translation[:, :2], axis=0), axis=-1)
    assert np.all(step[np.asarray(record["frames"]) - 1] == pytest.approx(0.25, abs=1e-5))
    assert motion_metrics(noisy)["jitter"] > 20.0 * clean["idle"]["jitter"]


def test_fps_mismatch_plays_20fps_data_as_30(walk, clean):
    noisy = _apply(walk, fps_mismatch=1.5)
    assert noisy.fps == walk.fps == 30.0
    assert abs(noisy.frame_count - walk.frame_count / 1.5) <= 1
    record = noisy.source["artifacts"][-1]
    assert record["true_fps"] == pytest.approx(20.0) and record["labelled_fps"] == 30.0
    out = motion_metrics(noisy)
    assert out["jitter"] > 2.5 * clean["walk"]["jitter"]  # jerk scales with the cube of the speed-up
    assert out["bone_std_mm"] < 1e-3


def test_lean_tilts_the_body(idle):
    base = first_frame_tilt(idle.joints)[0]
    tilted = _apply(idle, lean=12.0)
    assert first_frame_tilt(tilted.joints)[0] == pytest.approx(12.0, abs=3.0)
    assert base < 3.0
    # about the pelvis, forwards: the pelvis stays, the head moves towards the facing direction
    facing = quat.rotate(idle.rotations[0, 0].astype(np.float64), np.array([0.0, -1.0, 0.0]))[:2]
    head_move = tilted.joints[0, 15, :2] - idle.joints[0, 15, :2]
    assert np.allclose(tilted.joints[:, 0], idle.joints[:, 0], atol=1e-6)
    assert head_move @ facing / np.linalg.norm(facing) > 0.08  # ~0.45 m above the pelvis x sin(12 deg)


def test_records_follow_the_fixed_order_and_survive_a_file(tmp_path, walk):
    noisy = apply_artifacts(walk, {"float": 0.05, "jitter": 0.02, "skate": 0.2}, np.random.default_rng(3))
    names = [a["name"] for a in noisy.source["artifacts"]]
    assert names == ["jitter", "skate", "float"]
    assert noisy.source["artifacts"][0] == {"name": "jitter", "strength": 0.02, "unit": "rad"}
    assert walk.source["artifacts"] == []  # the input is not touched
    path = write_motions(tmp_path / "n.npz", [noisy])
    (back,) = read_motions(path)
    assert back.source["stored"]["artifacts"] == noisy.source["artifacts"]
    assert np.allclose(back.joints, noisy.joints)


def test_every_artifact_runs_on_joint_only_clips(walk):
    joints_only = walk.copy(rotations=None, root_translation=None, joints=walk.joints[:, :22])
    for name in ORDER:
        out = apply_artifacts(joints_only, {name: ARTIFACTS[name].default}, np.random.default_rng(1))
        assert out.joint_count == 22 and np.all(np.isfinite(out.joints))
        assert out.source["artifacts"][-1]["name"] == name


def test_parse_and_random_mixes():
    assert parse_artifacts(["float=0.1", "skate"]) == {"float": 0.1, "skate": ARTIFACTS["skate"].default}
    with pytest.raises(ValueError, match="unknown artifact"):
        parse_artifacts(["wobble=1"])
    with pytest.raises(ValueError, match="not a number"):
        parse_artifacts(["float=high"])
    with pytest.raises(ValueError, match="unknown artifact"):
        apply_artifacts(_clip("idle"), {"wobble": 1.0}, np.random.default_rng(0))
    mixes = [random_artifacts(np.random.default_rng(i)) for i in range(200)]
    assert mixes == [random_artifacts(np.random.default_rng(i)) for i in range(200)]
    clean = sum(1 for m in mixes if not m)
    assert 20 <= clean <= 60  # clean_share 0.2
    assert not any("float" in m and "sink" in m for m in mixes)
    for name in ORDER:
        present = [m[name] for m in mixes if name in m]
        assert present, name
        if name != "fps_mismatch":
            assert min(present) >= ARTIFACTS[name].low and max(present) <= ARTIFACTS[name].high
