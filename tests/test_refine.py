"""``morph-warp refine`` on CPU with a tiny checkpoint: selection, schema, exports, determinism, failures.

Inputs: the bundled MDM sample (a 196-frame run that a 1-iteration policy cannot imitate: it
terminates early) and a standing clip on the SMPL humanoid (held by near-zero residual actions:
accepted), so both sides of imitation selection run end to end.
"""

import contextlib
import io
import json
from pathlib import Path

import numpy as np
import pytest

from morph_warp.cli.main import main

from _tiny import SAMPLE


def _run(*argv) -> tuple[int, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(list(argv))
    return code, out.getvalue()


def standing_motion(frames: int, fps: float = 20.0, name: str = "stand"):
    from morph_warp.motion import quat
    from morph_warp.motion.body_shapes import smpl_body_shapes
    from morph_warp.motion.kinematics import forward_kinematics
    from morph_warp.motion.motion import Motion
    from morph_warp.motion.skeleton import smpl_skeleton
    from morph_warp.sim.humanoid_asset import standing_root_position

    root = np.tile(standing_root_position(smpl_body_shapes(), smpl_skeleton()), (frames, 1))
    rot = quat.identity((frames, 24))
    _, joints = forward_kinematics(rot, root)
    return Motion(joints=joints, fps=fps, rotations=rot, root_translation=root, name=name, condition="a person stands still")


@pytest.fixture(scope="module")
def files(tmp_path_factory, tiny_checkpoint):
    """The tiny checkpoint (train, 1 iteration of 4 worlds) and the input files."""
    from morph_warp.motion.formats import write_motions

    root = tmp_path_factory.mktemp("refine")
    write_motions(root / "stand.npz", [standing_motion(40)])
    write_motions(root / "short.npz", [standing_motion(8, name="short_a"), standing_motion(8, name="short_b"),
                                        standing_motion(8, name="short_c")])
    return {"root": root, "checkpoint": str(tiny_checkpoint), "stand": str(root / "stand.npz"),
            "short": str(root / "short.npz")}


@pytest.fixture(scope="module")
def full_run(files):
    """One refine of both inputs with every export."""
    r = files["root"] / "full"
    code, text = _run("refine", SAMPLE, files["stand"], str(r / "out.npz"), "--checkpoint", files["checkpoint"],
                      "--json", str(r / "report.json"), "--usd", str(r / "anim.usda"), "--bvh", str(r / "bvh"),
                      "--humanml3d", str(r / "hml"), "--rerun", str(r / "refine.rrd"))
    assert code == 0, text
    return {"dir": r, "out": r / "out.npz", "stdout": text}


def _refined(path):
    from morph_warp.motion.formats.refined import read_refined

    return read_refined(path)


def test_end_to_end_refine_selects_and_reports(full_run):
    from morph_warp.motion.formats import detect_format, read_motions
    from morph_warp.motion.kinematics import forward_kinematics
    from morph_warp.motion.preprocess import preprocess

    text = full_run["stdout"]
    for part in ("before (input)", "after (selected)", "Penetrate mm", "Float mm", "Skate mm", "PFC", "MPJPE mm", "IFR",
                 "x real time"):
        assert part in text, part
    data = _refined(full_run["out"])
    assert data.up_axis == "Z" and data.meta["tau_m"] == 0.5 and data.meta["checkpoint"].endswith("checkpoint.pt")
    assert data.meta["batch"] == 64 and data.meta["worlds"] == 2  # no --batch on cpu: 64, at most the clip count
    run, stand = data.clips
    assert run.name.startswith("run_in_circle") and run.condition == "A person is running in circle"
    # the clean standing clip survives: simulated to its end and accepted, within a few cm
    assert stand.accepted and not stand.failed and stand.mpjpe_mm < 100.0
    assert stand.refined_joints.shape == (40, 24, 3) and stand.simulated_frames == 60  # 2 s at 20 and at 30 Hz
    # frame 0 is the reference state: the (preprocessed) input pose
    assert np.abs(stand.refined_joints[0] - stand.input_joints[0]).max() < 2e-3
    # the policy is not trained for running: the sample's simulation fails and the input is kept
    for clip in data.clips:
        assert clip.accepted == (not clip.failed and clip.mpjpe_mm < 500.0)
        np.testing.assert_array_equal(clip.joints, clip.refined_joints if clip.accepted else clip.input_joints)
        assert clip.metrics_after == (clip.metrics_refined if clip.accepted else clip.metrics_before)
        _, fk = forward_kinematics(clip.refined_rotations, clip.refined_root_translation)
        np.testing.assert_allclose(fk, clip.refined_joints, atol=1e-5)
        np.testing.assert_allclose(clip.refined_body_q[..., :3], clip.refined_joints, atol=1e-6)
        np.testing.assert_allclose(np.linalg.norm(clip.refined_body_q[..., 3:], axis=-1), 1.0, atol=1e-5)
    if run.failed:
        assert not run.accepted and run.refined_joints.shape[0] < 196
    # MPJPE is against the preprocessed input over the refined frames
    from morph_warp.metrics import mpjpe_mm

    pre = preprocess(read_motions(SAMPLE)[0])[0]
    t = run.refined_joints.shape[0]
    assert run.mpjpe_mm == pytest.approx(mpjpe_mm(pre.joints[:t], run.refined_joints), rel=1e-6)
    report = json.loads((full_run["dir"] / "report.json").read_text())
    summary = report["summary"]
    assert summary["clips"] == 2 and summary["accepted"] == sum(c.accepted for c in data.clips)
    assert summary["ifr"] == pytest.approx(summary["rejected"] / 2)
    assert [c["name"] for c in report["clips"]] == [run.name, stand.name]
    assert report["speed"]["real_time_factor"] > 0
    # the output reads back as motion files: the selected motion of each clip
    assert detect_format(full_run["out"]) == "refined"
    selected = read_motions(full_run["out"])
    np.testing.assert_allclose(selected[1].joints, stand.refined_joints)
    assert selected[1].rotations is not None and selected[0].joint_count == (24 if run.accepted else 22)


def test_default_batch_follows_the_device(capsys):
    from morph_warp.pipeline.loop import LoopConfig, check
    from morph_warp.pipeline.refine import BATCH_BY_DEVICE, default_batch

    assert default_batch("cpu") == BATCH_BY_DEVICE["cpu"] == 64
    assert default_batch("cuda") == default_batch("cuda:1") == BATCH_BY_DEVICE["cuda"] == 4096
    for command in ("refine", "loop"):
        with pytest.raises(SystemExit):
            main([command, "--help"])
        assert "default: 4096 with --device cuda, 64 on cpu" in " ".join(capsys.readouterr().out.split()), command
    check(LoopConfig(out="unused"))  # the loop's batch given as none passes its checks


def test_tau_zero_keeps_every_input_with_the_same_simulation(files, full_run, tmp_path):
    out = tmp_path / "tau0.npz"
    code, text = _run("refine", SAMPLE, files["stand"], str(out), "--checkpoint", files["checkpoint"], "--tau", "0")
    assert code == 0, text
    assert "IFR 100.0%" in text
    base = _refined(full_run["out"]).clips
    for clip, ref in zip(_refined(out).clips, base):
        assert not clip.accepted
        np.testing.assert_array_equal(clip.joints, clip.input_joints)
        assert clip.metrics_after == clip.metrics_before
        np.testing.assert_array_equal(clip.refined_body_q, ref.refined_body_q)


def test_same_seed_gives_identical_output_with_the_bundled_default(files, full_run, tmp_path, monkeypatch):
    from morph_warp.pipeline import policy

    # the bundled default (assets/default_policy.pt) is used when --checkpoint is not given
    monkeypatch.setattr(policy, "bundled_checkpoint", lambda: Path(files["checkpoint"]))
    out = tmp_path / "again.npz"
    code, text = _run("refine", SAMPLE, files["stand"], str(out))
    assert code == 0, text
    with np.load(full_run["out"]) as a, np.load(out) as b:
        assert sorted(a.files) == sorted(b.files)
        for key in a.files:
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)


def test_more_clips_than_worlds_run_in_batches(files, full_run, tmp_path):
    out = tmp_path / "batched.npz"
    code, text = _run("refine", files["stand"], SAMPLE, files["short"], str(out), "--checkpoint", files["checkpoint"],
                      "--batch", "2")
    assert code == 0, text
    clips = _refined(out).clips
    assert [c.name for c in clips][:2] == ["stand", _refined(full_run["out"]).clips[0].name]
    assert [c.name for c in clips][2:] == ["short_a", "short_b", "short_c"]
    # batch 2 of 3 pads its second world with a repeated clip; the three identical clips agree
    np.testing.assert_allclose(clips[3].refined_joints, clips[2].refined_joints, atol=1e-5)
    np.testing.assert_allclose(clips[4].refined_joints, clips[2].refined_joints, atol=1e-5)
    assert all(c.refined_joints.shape == (8, 24, 3) and c.accepted for c in clips[2:])
    stand = _refined(full_run["out"]).clips[1]
    np.testing.assert_allclose(clips[0].refined_joints, stand.refined_joints, atol=1e-3)


def _random_clip(rng, frames: int, refined_frames: int, accepted: bool, joints: int = 22):
    from morph_warp.motion import quat
    from morph_warp.motion.formats.refined import RefinedClip
    from morph_warp.motion.kinematics import forward_kinematics

    rot = quat.random((refined_frames, 24), rng, 0.5)
    root = rng.normal(size=(refined_frames, 3)) + [0.0, 0.0, 1.0]
    g, p = forward_kinematics(rot, root)
    metrics = {"penetrate_mm": float(rng.uniform()), "pfc": float("nan")}
    return RefinedClip(name=f"c{frames}", condition="a person walks", fps=20.0, input_joints=rng.normal(size=(frames, joints, 3)),
                       refined_joints=p, refined_body_q=np.concatenate([p, g], -1), refined_rotations=rot,
                       refined_root_translation=root, mpjpe_mm=12.5, accepted=accepted, failed=refined_frames < frames,
                       simulated_frames=refined_frames * 3 // 2, metrics_before=metrics, metrics_after=metrics,
                       metrics_refined=None if refined_frames < 4 else {"float_mm": 1.0},
                       source={"path": "x.npy", "fps_in": 20.0})


@pytest.mark.parametrize("up_axis", ["Z", "Y"])
def test_schema_round_trip(tmp_path, up_axis):
    from morph_warp.motion.formats import read_motions
    from morph_warp.motion.formats import refined as fmt
    from morph_warp.motion.frames import zup_to_yup
    from morph_warp.motion.kinematics import forward_kinematics
    from morph_warp.motion.skeleton import smpl_skeleton

    rng = np.random.default_rng(4)
    clips = [_random_clip(rng, 10, 10, True, 24), _random_clip(rng, 12, 3, False)]
    path = fmt.write(tmp_path / "r.npz", clips, meta={"tau_m": 0.5, "ifr": 0.5}, up_axis=up_axis)
    back = fmt.read_refined(path)
    assert back.up_axis == up_axis and back.meta == {"tau_m": 0.5, "ifr": 0.5}
    for a, b in zip(clips, back.clips):
        for name in ("name", "condition", "fps", "accepted", "failed", "simulated_frames", "mpjpe_mm", "source"):
            assert getattr(b, name) == getattr(a, name), name
        assert b.metrics_before == {"penetrate_mm": a.metrics_before["penetrate_mm"], "pfc": None}
        assert b.metrics_refined == a.metrics_refined
        for name in ("input_joints", "refined_joints", "refined_body_q", "refined_rotations", "refined_root_translation"):
            np.testing.assert_allclose(getattr(b, name), getattr(a, name), atol=2e-6, err_msg=name)
    with np.load(path) as npz:
        assert str(npz["format"]) == fmt.FORMAT_TAG and int(npz["version"]) == fmt.VERSION and int(npz["clip_count"]) == 2
        stored = npz["clip_0000/refined_joints"]
        expected = zup_to_yup(clips[0].refined_joints) if up_axis == "Y" else clips[0].refined_joints
        np.testing.assert_allclose(stored, expected, atol=1e-6)
        if up_axis == "Y":
            # forward kinematics on the Y-up skeleton gives the stored Y-up joints
            sk = smpl_skeleton()
            yup = type(sk)(sk.names, sk.parents, zup_to_yup(sk.offsets))
            _, p = forward_kinematics(npz["clip_0000/refined_rotations"], npz["clip_0000/refined_root_translation"], yup)
            np.testing.assert_allclose(p, stored, atol=1e-5)
        np.testing.assert_array_equal(npz["clip_0001/joints"], npz["clip_0001/input_joints"])
    motions = read_motions(path)
    assert [m.joint_count for m in motions] == [24, 22] and motions[0].rotations is not None
    assert motions[0].source["accepted"] is True and motions[1].source["up_axis"] == up_axis


def test_schema_refuses_malformed_files(tmp_path):
    from morph_warp.errors import InputError
    from morph_warp.motion.formats import refined as fmt

    clip = _random_clip(np.random.default_rng(0), 6, 6, True, 24)
    arrays = {"format": np.array(fmt.FORMAT_TAG), "version": np.array(1), "up_axis": np.array("Z"),
              "clip_count": np.array(1), "meta_json": np.array("{}"), **fmt.clip_arrays(0, clip)}
    for drop, problem in (("clip_0000/refined_rotations", "missing array"), ("up_axis", "missing array")):
        np.savez(tmp_path / "bad.npz", **{k: v for k, v in arrays.items() if k != drop})
        with pytest.raises(InputError, match=problem):
            fmt.read_refined(tmp_path / "bad.npz")
    np.savez(tmp_path / "bad.npz", **{**arrays, "version": np.array(2)})
    with pytest.raises(InputError, match="version 2"):
        fmt.read_refined(tmp_path / "bad.npz")
    np.savez(tmp_path / "bad.npz", **{**arrays, "clip_0000/refined_body_q": np.zeros((5, 24, 7))})
    with pytest.raises(InputError, match="refined_body_q"):
        fmt.read_refined(tmp_path / "bad.npz")
    with pytest.raises(ValueError, match="accepted"):
        _random_clip(np.random.default_rng(0), 6, 4, True)


def test_usd_opens_with_the_skeleton_joints_and_time_samples(full_run):
    from pxr import Usd, UsdGeom, UsdSkel

    from morph_warp.motion.skeleton import smpl_skeleton

    data = _refined(full_run["out"])
    stage = Usd.Stage.Open(str(full_run["dir"] / "anim.usda"))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z and stage.GetTimeCodesPerSecond() == 20.0
    roots = [p for p in stage.Traverse() if p.IsA(UsdSkel.Root)]
    assert len(roots) == 2
    names = smpl_skeleton().names
    cache = UsdSkel.Cache()
    for prim, clip in zip(roots, data.clips):
        assert prim.GetCustomDataByKey("morph_warp:accepted") == clip.accepted
        skel = UsdSkel.Skeleton(stage.GetPrimAtPath(prim.GetPath().AppendChild("Skeleton")))
        tokens = list(skel.GetJointsAttr().Get())
        assert len(tokens) == 24 and [t.split("/")[-1] for t in tokens] == list(names)
        assert tokens[4] == "pelvis/left_hip/left_knee"
        anim = UsdSkel.Animation(stage.GetPrimAtPath(prim.GetPath().AppendPath("Skeleton/Motion")))
        frames = clip.joints.shape[0]
        assert anim.GetRotationsAttr().GetTimeSamples() == [float(k) for k in range(frames)]
        assert len(anim.GetTranslationsAttr().GetTimeSamples()) == frames
        if clip.accepted:
            # UsdSkel's own posing of the skeleton reproduces the refined joints (Gf quaternions are w, x, y, z)
            cache.Populate(UsdSkel.Root(prim), Usd.TraverseInstanceProxies())
            query = cache.GetSkelQuery(skel)
            for k in (0, frames // 2, frames - 1):
                pos = np.array([list(m.ExtractTranslation()) for m in query.ComputeJointSkelTransforms(float(k))])
                np.testing.assert_allclose(pos, clip.refined_joints[k], atol=1e-5)
            q = anim.GetRotationsAttr().Get(1.0)[5]
            np.testing.assert_allclose([*q.GetImaginary(), q.GetReal()], clip.refined_rotations[1, 5], atol=1e-6)


def test_usd_y_up_stage(tmp_path):
    from pxr import Usd, UsdGeom, UsdSkel

    from morph_warp.motion.frames import zup_to_yup
    from morph_warp.pipeline.usd_export import write_usd

    clip = _random_clip(np.random.default_rng(2), 5, 5, True, 24)
    write_usd(tmp_path / "y.usda", [clip.refined_motion()], up_axis="Y")
    stage = Usd.Stage.Open(str(tmp_path / "y.usda"))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/Motions/c5/Skeleton"))
    cache = UsdSkel.Cache()
    cache.Populate(UsdSkel.Root(stage.GetPrimAtPath("/Motions/c5")), Usd.TraverseInstanceProxies())
    pos = np.array([list(m.ExtractTranslation()) for m in cache.GetSkelQuery(skel).ComputeJointSkelTransforms(3.0)])
    np.testing.assert_allclose(pos, zup_to_yup(clip.refined_joints[3]), atol=1e-5)


def test_bvh_rereads(full_run):
    from morph_warp.motion.formats import read_motions

    data = _refined(full_run["out"])
    files = sorted((full_run["dir"] / "bvh").glob("*.bvh"))
    assert [f.stem for f in files] == sorted(c.name for c in data.clips)
    for clip in data.clips:
        m = read_motions(full_run["dir"] / "bvh" / f"{clip.name}.bvh")[0]
        assert m.frame_count == clip.joints.shape[0] and m.fps == 20.0
        if clip.accepted:
            np.testing.assert_allclose(m.joints, clip.refined_joints, atol=1e-4)
        else:  # the input's joints, retargeted onto the SMPL skeleton by IK
            assert np.linalg.norm(m.joints[:, :22] - clip.input_joints, axis=-1).mean() < 0.05


def test_humanml3d_layout(full_run):
    from morph_warp.motion.frames import zup_to_yup

    d = full_run["dir"] / "hml"
    data = _refined(full_run["out"])
    assert (d / "all.txt").read_text().split() == [c.name for c in data.clips]
    for clip in data.clips:
        joints = np.load(d / "new_joints" / f"{clip.name}.npy")
        np.testing.assert_allclose(joints, zup_to_yup(clip.joints[:, :22]), atol=1e-6)
        caption, tokens, start, end = (d / "texts" / f"{clip.name}.txt").read_text().strip().split("#")
        assert caption == clip.condition and (start, end) == ("0.0", "0.0")
        assert all(t.endswith("/OTHER") for t in tokens.split())


def test_rerun_recording_has_both_skeletons_per_clip(full_run):
    from rerun.chunk import RrdReader

    data = _refined(full_run["out"])
    chunks = RrdReader(full_run["dir"] / "refine.rrd").store().stream().to_chunks()
    paths = {c.entity_path for c in chunks}
    for w in (0, 1):
        for leaf in ("reference/joints", "reference/bones", "simulated/joints", "simulated/contacts", "reward/pos",
                     "reward/total", "mpjpe_mm"):
            assert f"/world_{w}/{leaf}" in paths, leaf
    # every clip is drawn for the longest clip's length at the policy rate (196 frames at 20 fps -> 294 at 30 Hz)
    rows = sum(c.num_rows for c in chunks if c.entity_path == "/world_1/simulated/joints")
    assert rows == 294 and max(c.simulated_frames for c in data.clips) <= 294


@pytest.mark.parametrize("where", ["simulation", "writing"])
def test_no_out_file_when_it_fails_midway(files, tmp_path, monkeypatch, where):
    from morph_warp.pipeline.policy import Policy

    if where == "simulation":
        calls = []
        real_act = Policy.act

        def act(self, obs):
            calls.append(1)
            if len(calls) == 3:
                raise RuntimeError("policy crashed")
            return real_act(self, obs)

        monkeypatch.setattr(Policy, "act", act)
        expected = RuntimeError
    else:
        def half_write(fh, **arrays):
            fh.write(b"PK\x03\x04 truncated")
            raise OSError("disk full")

        monkeypatch.setattr(np, "savez", half_write)
        expected = OSError
    out = tmp_path / "out" / "never.npz"
    with pytest.raises(expected):
        _run("refine", files["short"], str(out), "--checkpoint", files["checkpoint"], "--json", str(tmp_path / "out" / "r.json"))
    assert not out.exists()
    left = sorted(p.name for p in out.parent.iterdir()) if out.parent.exists() else []
    assert left == ([] if where == "simulation" else ["r.json"]), left


@pytest.mark.parametrize("case, problem", [
    ("missing input", "no such file"),
    ("out not npz", "OUT must be a .npz"),
    ("negative tau", "--tau"),
    ("usd suffix", ".usda"),
    ("garbage checkpoint", "checkpoint"),
    ("no bundled checkpoint", "no bundled checkpoint is installed"),
    ("3-frame clip", "at least 4"),
    ("mixed up axes", "mix Y-up and Z-up"),
])
def test_bad_input_exits_2_with_one_line(files, tmp_path, capsys, monkeypatch, case, problem):
    from morph_warp.motion.formats import write_motions
    from morph_warp.pipeline import policy

    out = tmp_path / "never.npz"
    args = [files["stand"], str(out), "--checkpoint", files["checkpoint"]]
    if case == "missing input":
        args[0] = str(tmp_path / "missing.npy")
    elif case == "out not npz":
        args[1] = str(tmp_path / "out.npy")
    elif case == "negative tau":
        args += ["--tau", "-1"]
    elif case == "usd suffix":
        args += ["--usd", str(tmp_path / "a.fbx")]
    elif case == "garbage checkpoint":
        (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
        args[3] = str(tmp_path / "bad.pt")
    elif case == "no bundled checkpoint":
        monkeypatch.setattr(policy, "bundled_checkpoint", lambda: None)
        args = args[:2]
    elif case == "3-frame clip":
        write_motions(tmp_path / "tiny.npz", [standing_motion(3)])
        args[0] = str(tmp_path / "tiny.npz")
    elif case == "mixed up axes":
        args = [SAMPLE, *args, "--keep-convention"]
    assert main(["refine", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("morph-warp refine: error:") and problem in err and "\n" not in err, err
    assert not out.exists() and not (tmp_path / "out.npy").exists()


def test_input_up_axis():
    from morph_warp.errors import InputError
    from morph_warp.pipeline.refine import input_up_axis

    a, b = standing_motion(4), standing_motion(4)
    a.source, b.source = {"format": "mdm"}, {"format": "bvh"}
    assert input_up_axis([a, b]) == "Y"
    b.source = {"format": "amass"}
    with pytest.raises(InputError):
        input_up_axis([a, b])
    a.source = {"format": "refined", "up_axis": "Z"}
    assert input_up_axis([a, b]) == "Z"


def test_exported_policy_file_loads_the_same_policy(files, tmp_path):
    import importlib.util
    from pathlib import Path

    import torch

    from morph_warp.pipeline.policy import load_policy

    spec = importlib.util.spec_from_file_location("export_policy", Path(__file__).parents[1] / "scripts" / "export_policy.py")
    export_policy = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(export_policy)
    source_config = torch.load(files["checkpoint"], map_location="cpu", weights_only=True)["config"]
    prefix = str(Path(source_config["out"]).parent)
    # what the bundled default goes through
    export_policy.export(files["checkpoint"], tmp_path / "slim.pt", [(prefix, "RUNS")])
    slim_data = torch.load(tmp_path / "slim.pt", map_location="cpu", weights_only=True)
    assert slim_data["config"]["out"] == "RUNS" + source_config["out"][len(prefix):]
    assert slim_data["config"]["ppo"] == source_config["ppo"]
    assert "optimizer" not in slim_data["runner"]["ppo"] and "vae" not in slim_data
    assert not any(k.startswith("critic.") for k in slim_data["runner"]["ppo"]["actor_critic"])
    assert (tmp_path / "slim.pt").stat().st_size < 0.5 * Path(files["checkpoint"]).stat().st_size
    full, slim = load_policy(files["checkpoint"]), load_policy(tmp_path / "slim.pt")
    assert (slim.observation_size, slim.action_size) == (full.observation_size, 69) and slim.iteration == 1
    assert slim.env_config.gains == full.env_config.gains and slim.normalizer is not None
    obs = torch.randn(3, full.observation_size)
    torch.testing.assert_close(slim.act(obs), full.act(obs))
    assert not torch.equal(full.act(obs), full.actor_critic.act_inference(obs)), "observations are normalised first"


def test_a_training_only_body_bound_does_not_fail_a_refined_clip(files):
    """``max_body_error_m`` and ``max_root_drift_m`` end training episodes; refine (and training's evaluation) judge
    failure by the mean error alone, so a policy trained with bounds that every frame breaks refines as one trained
    without them."""
    import dataclasses

    from morph_warp.pipeline.policy import load_policy
    from morph_warp.pipeline.refine import simulate
    from morph_warp.sim.reference import build_reference

    policy = load_policy(files["checkpoint"])
    bounded = dataclasses.replace(policy, env_config=dataclasses.replace(policy.env_config, max_body_error_m=1e-6,
                                                                            max_root_drift_m=1e-6))
    reference = build_reference([standing_motion(12)], 30.0)
    free_sims, info = simulate(reference, policy, device="cpu", batch=1, seed=0)
    bound_sims, _ = simulate(reference, bounded, device="cpu", batch=1, seed=0)
    assert not free_sims[0].failed and not bound_sims[0].failed
    assert free_sims[0].body_q.shape[0] == reference.clip_length[0] > 10
    # the simulate stage's parts: every step after frame 0 run, the parts within the stage's wall time
    parts = info["simulate_parts"]
    assert parts["steps"] == reference.clip_length[0] - 1 and parts["batches"] == 1
    assert min(parts["start_s"], parts["first_step_s"], parts["download_s"]) > 0
    assert parts["start_s"] + parts["first_step_s"] + parts["download_s"] < info["simulate_s"]
    np.testing.assert_array_equal(bound_sims[0].body_q, free_sims[0].body_q)


def test_prebuilt_humanoid_worlds_give_the_same_refine(files, monkeypatch):
    """``prebuild_worlds``: the env's humanoid worlds are built while the clips are prepared and used by the env;
    the refined motions equal those of a run that builds them in the env."""
    from morph_warp.pipeline.policy import load_policy
    from morph_warp.pipeline.refine import refine_motions

    import morph_warp.sim.env as env_module

    builds = []
    real_build = env_module.build_env_worlds
    monkeypatch.setattr(env_module, "build_env_worlds", lambda cfg, device=None: builds.append(cfg.world_count)
                        or real_build(cfg, device))
    policy = load_policy(files["checkpoint"])
    clips = [standing_motion(12, name=f"s{i}") for i in range(3)]
    plain = refine_motions(clips, policy, device="cpu", batch=3, workers=1)
    pre = refine_motions(clips, policy, device="cpu", batch=3, workers=1, prebuild_worlds=True)
    assert plain.stats["prebuilt_worlds"] == 0 and pre.stats["prebuilt_worlds"] == 3
    assert builds == [3, 3]  # one build a run: the prebuilt worlds are the env's
    assert pre.timings["prebuild_s"] > 0 and plain.timings["prebuild_s"] == 0
    for a, b in zip(plain.simulated, pre.simulated):
        np.testing.assert_array_equal(a.body_q, b.body_q)
    assert [c.accepted for c in plain.clips] == [c.accepted for c in pre.clips]
    # the world count comes from the inputs' durations (chunks.unit_count), so a batch larger than the clips works too
    roomy = refine_motions(clips, policy, device="cpu", batch=4, workers=1, prebuild_worlds=True)
    assert roomy.stats["prebuilt_worlds"] == 3 and builds == [3, 3, 3]
    # on CPU, where the worker processes simulate two batches or more in envs of their own, nothing is prebuilt
    pooled = refine_motions(clips, policy, device="cpu", batch=2, workers=2, prebuild_worlds=True)
    assert pooled.stats["prebuilt_worlds"] == 0 and pooled.timings["prebuild_s"] == 0
