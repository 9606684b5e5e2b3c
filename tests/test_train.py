"""``morph-warp train`` / ``view`` on CPU: outputs, checkpoints (resume, SIGKILL, SIGINT), rerun recording, flags."""

import contextlib
import io
import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from morph_warp.assets import asset_path
from morph_warp.cli.main import main

from _train_process import spawn_train, wait_until

SAMPLE = str(asset_path("samples/run_in_circle_results.npy"))
# 4 worlds, 8 steps per world per iteration, small networks, one VAE epoch: seconds per iteration on CPU
TINY = ["--worlds", "4", "--ppo.steps-per-env", "8", "--ppo.minibatches", "2", "--ppo.epochs", "2",
        "--ppo.actor-hidden", "64", "64", "--ppo.critic-hidden", "64", "64",
        "--vae.epochs", "1", "--vae.min-steps", "0", "--vae.hidden", "32", "--vae.latent-dim", "8",
        "--checkpoint-every", "1", "--rerun-steps", "10"]
STEPS_PER_ITERATION = 4 * 8


def _train(*argv) -> tuple[int, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["train", *argv])
    return code, out.getvalue()


def _history(directory: Path) -> list[dict]:
    return [json.loads(line) for line in (directory / "history.jsonl").read_text().splitlines()]


def _load(path):
    return torch.load(path, map_location="cpu", weights_only=True)


def _assert_plain(value, where="checkpoint"):
    """Only tensors, containers, str, numbers, bools and None (what weights_only promises)."""
    if isinstance(value, dict):
        for k, v in value.items():
            assert isinstance(k, (str, int)), where
            _assert_plain(v, f"{where}[{k!r}]")
    elif isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            _assert_plain(v, f"{where}[{i}]")
    else:
        assert value is None or isinstance(value, (torch.Tensor, bool, int, float, str)), (where, type(value))


@pytest.fixture(scope="module")
def first_run(tmp_path_factory):
    """A 2-iteration run with a rerun recording (shared by several tests; they only read it)."""
    root = tmp_path_factory.mktemp("train")
    start = time.perf_counter()
    code, text = _train("--motions", SAMPLE, "--out", str(root / "run"), "--iterations", "2",
                        "--rerun", str(root / "rollout.rrd"), "--seed", "3", "--eval-every", "2", *TINY)
    assert code == 0, text
    return {"dir": root / "run", "rrd": root / "rollout.rrd", "stdout": text, "seconds": time.perf_counter() - start}


def test_run_writes_checkpoint_history_curves_metrics(first_run):
    d, text = first_run["dir"], first_run["stdout"]
    lines = [line for line in text.splitlines() if line.startswith("it ")]
    assert [line.split(" |")[0] for line in lines] == ["it 1/2", "it 2/2"]
    for part in ("steps/s", "rot ", "pos ", "vel ", "angvel ", "energy ", "prior ", "total ", "success ", "mpjpe ",
                 "hard-neg max/min ", "kl ", "clipfrac "):
        assert part in lines[0]
    history = _history(d)
    assert [r["iteration"] for r in history] == [1, 2]
    assert [r["env_steps"] for r in history] == [STEPS_PER_ITERATION, 2 * STEPS_PER_ITERATION]
    for key in ("reward/rot", "reward/energy", "reward/prior", "mpjpe_mm", "approx_kl", "clip_fraction",
                "weight_min", "weight_max", "weight_spread"):
        assert np.isfinite(history[-1][key]), key
    metrics = json.loads((d / "metrics.json").read_text())
    assert metrics["iteration"] == 2 and metrics["env_steps"] == 2 * STEPS_PER_ITERATION and not metrics["interrupted"]
    assert metrics["last"]["iteration"] == 2
    # the set-up before the first iteration is timed apart from the loop (whose clock --minutes reads)
    assert 0 < metrics["setup_s_this_run"] < first_run["seconds"] and 0 < metrics["wall_s_this_run"] < first_run["seconds"]
    assert f"set up in {metrics['setup_s_this_run']:.1f} s" in text
    png = (d / "curves.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    names = sorted(p.name for p in d.iterdir())
    assert names == ["checkpoint.prev.pt", "checkpoint.pt", "curves.png", "history.jsonl", "metrics.json"]


def test_evaluation_every_k_iterations_matches_evaluating_the_checkpoint(first_run):
    from morph_warp.pipeline.evaluate import evaluate_clips
    from morph_warp.pipeline.policy import load_policy
    from morph_warp.pipeline.train import load_motions
    from morph_warp.sim.reference import build_reference

    d = first_run["dir"]
    history = _history(d)
    assert "eval/completed" not in history[0] and 0.0 <= history[1]["eval/completed"] <= 1.0
    assert "eval at iteration 2:" in first_run["stdout"]
    last = json.loads((d / "metrics.json").read_text())["last_eval"]
    policy = load_policy(d / "checkpoint.pt")  # the networks of iteration 2, evaluated afresh
    reference = build_reference(load_motions([SAMPLE]), policy.env_config.control_hz)
    again = evaluate_clips(reference, policy)
    assert again["eval/clips"] == last["eval/clips"] == reference.clip_count
    assert again["eval/completed"] == last["eval/completed"] == history[1]["eval/completed"]
    assert again["eval/mpjpe_mm"] == pytest.approx(last["eval/mpjpe_mm"], rel=1e-6)
    assert sorted(last["eval/per_clip"]) == sorted(reference.names) and again["eval/mpjpe_mm"] > 0
    assert again["eval/survived"] == pytest.approx(last["eval/survived"], rel=1e-6)
    shares = [share for _, _, share in last["eval/per_clip"].values()]
    assert last["eval/survived"] == pytest.approx(np.mean(shares), abs=1e-3)
    for done, _, share in last["eval/per_clip"].values():
        assert share == 1.0 if done else 0.0 < share < 1.0


def test_one_evaluator_for_policy_after_policy_matches_new_envs(first_run):
    """Training keeps one env for all its evaluations (``ClipEvaluator``): evaluating iteration 1's networks in
    between leaves iteration 2's results exactly those of an env of their own, and the env is built once."""
    from morph_warp.pipeline.evaluate import ClipEvaluator, evaluate_clips
    from morph_warp.pipeline.policy import load_policy
    from morph_warp.pipeline.train import load_motions
    from morph_warp.sim.reference import build_reference

    d = first_run["dir"]
    second, first = load_policy(d / "checkpoint.pt"), load_policy(d / "checkpoint.prev.pt")
    assert (first.iteration, second.iteration) == (1, 2)
    reference = build_reference(load_motions([SAMPLE]), second.env_config.control_hz)
    evaluator = ClipEvaluator(reference)
    runs = [evaluator(second)]
    env = evaluator.env
    runs += [evaluator(first), evaluator(second)]
    assert evaluator.env is env
    fresh = [evaluate_clips(reference, p) for p in (second, first, second)]
    assert runs == fresh
    assert runs[0]["eval/per_clip"] != runs[1]["eval/per_clip"] or runs[0]["eval/mpjpe_mm"] != runs[1]["eval/mpjpe_mm"]


def test_checkpoint_loads_with_weights_only_and_holds_everything(first_run):
    from morph_warp.prior import MotionVAE

    ckpt = _load(first_run["dir"] / "checkpoint.pt")
    _assert_plain(ckpt)
    assert ckpt["format"] == "morph-warp-train" and ckpt["iteration"] == 2 and ckpt["seed"] == 3
    assert ckpt["env_steps"] == 2 * STEPS_PER_ITERATION
    ppo = ckpt["runner"]["ppo"]
    assert any(k.startswith("actor.") for k in ppo["actor_critic"]) and any(k.startswith("critic.") for k in ppo["actor_critic"])
    assert set(ppo["normalizer"]) == {"mean", "var", "count"} and float(ppo["normalizer"]["count"]) == 2 * STEPS_PER_ITERATION
    assert ppo["optimizer"]["state"], "the optimiser state is saved"
    vae = MotionVAE.from_state_dict(ckpt["vae"]["state_dict"])
    assert vae.latent_dim == 8 and vae.hidden == (32,) and ckpt["vae"]["config"]["epochs"] == 1
    assert ckpt["env"]["weights"].shape == (1,) and len(ckpt["env"]["clip_names"]) == 1
    cfg = ckpt["config"]
    assert cfg["env"]["world_count"] == 4 and cfg["ppo"]["actor_hidden"] == [64, 64] and cfg["w_prior"] == 0.1
    assert cfg["motions"] == [SAMPLE]
    for name in ("python", "morph-warp", "torch", "warp-lang", "newton", "numpy", "rerun-sdk"):
        assert ckpt["versions"][name]
    assert _load(first_run["dir"] / "checkpoint.prev.pt")["iteration"] == 1


def test_resume_carries_the_run_to_4_iterations(first_run, tmp_path):
    d = tmp_path / "run"
    shutil.copytree(first_run["dir"], d)
    # only the run's own flags: the networks' sizes etc. come from the checkpoint's config
    code, text = _train("--motions", SAMPLE, "--out", str(d), "--iterations", "4", "--resume",
                        "--ppo.learning-rate", "1e-4", "--ppo.desired-kl", "none")
    assert code == 0, text
    assert "resuming from" in text and "it 3/4" in text and "it 4/4" in text and "it 2/4" not in text
    history = _history(d)
    assert [r["iteration"] for r in history] == [1, 2, 3, 4]
    assert [r["env_steps"] for r in history] == [STEPS_PER_ITERATION * i for i in (1, 2, 3, 4)]
    # flags given at resume override the saved config: a fixed learning rate from iteration 3 on
    assert [r["learning_rate"] for r in history[2:]] == [pytest.approx(1e-4)] * 2
    ckpt = _load(d / "checkpoint.pt")
    assert ckpt["iteration"] == 4 and ckpt["env_steps"] == 4 * STEPS_PER_ITERATION
    assert ckpt["config"]["ppo"]["actor_hidden"] == [64, 64] and ckpt["config"]["seed"] == 3
    assert ckpt["config"]["ppo"]["desired_kl"] is None and ckpt["config"]["ppo"]["learning_rate"] == 1e-4
    assert _load(d / "checkpoint.prev.pt")["iteration"] == 3
    # the VAE was loaded, not retrained
    first = _load(first_run["dir"] / "checkpoint.pt")["vae"]["state_dict"]
    for k, v in ckpt["vae"]["state_dict"].items():
        torch.testing.assert_close(v, first[k])
    assert json.loads((d / "metrics.json").read_text())["iterations_this_run"] == 2


def test_a_run_evaluates_its_final_networks(first_run, tmp_path):
    d = tmp_path / "run"
    shutil.copytree(first_run["dir"], d)
    code, text = _train("--motions", SAMPLE, "--out", str(d), "--iterations", "5", "--resume", "--eval-every", "2")
    assert code == 0, text
    assert "eval at iteration 4:" in text and "final eval at iteration 5:" in text
    metrics = json.loads((d / "metrics.json").read_text())
    assert metrics["last_eval_iteration"] == 5 and metrics["last_eval"]["eval/clips"] == 1
    # the history keeps the periodic evaluations only
    assert [r["iteration"] for r in _history(d) if "eval/completed" in r] == [2, 4]


def test_init_starts_a_new_run_from_a_policy(first_run, tmp_path):
    src = _load(first_run["dir"] / "checkpoint.pt")
    d = tmp_path / "run"
    # no network flags: the sizes come from the policy file's PPO config
    code, text = _train("--motions", SAMPLE, "--out", str(d), "--iterations", "0", "--init",
                        str(first_run["dir"] / "checkpoint.pt"), "--worlds", "4", "--vae.epochs", "1", "--vae.min-steps", "0")
    assert code == 0, text
    assert "policy initialised from" in text and "its iteration 2" in text
    ckpt = _load(d / "checkpoint.pt")
    assert ckpt["iteration"] == 0 and ckpt["config"]["ppo"]["actor_hidden"] == [64, 64]
    # the learning rate starts where the policy's run ended
    assert ckpt["config"]["ppo"]["learning_rate"] == pytest.approx(src["runner"]["ppo"]["learning_rate"])
    new, old = ckpt["runner"]["ppo"], src["runner"]["ppo"]
    actor = [k for k in old["actor_critic"] if k.startswith("actor.")]
    assert actor and all(torch.equal(new["actor_critic"][k], old["actor_critic"][k]) for k in actor)
    for k, v in old["normalizer"].items():
        torch.testing.assert_close(new["normalizer"][k], v)
    critic = [k for k in old["actor_critic"] if k.startswith("critic.") and k.endswith("weight")]
    assert not any(torch.equal(new["actor_critic"][k], old["actor_critic"][k]) for k in critic)


def test_init_widens_a_policy_for_lookahead_and_refine_runs_it(first_run, tmp_path, capsys):
    from morph_warp.kernels.imitation import observation_size
    from morph_warp.pipeline.policy import load_policy
    from morph_warp.pipeline.refine import read_inputs, refine_motions

    src = _load(first_run["dir"] / "checkpoint.pt")["runner"]["ppo"]
    d = tmp_path / "run"
    code, text = _train("--motions", SAMPLE, "--out", str(d), "--iterations", "1", "--init",
                        str(first_run["dir"] / "checkpoint.pt"), "--init-critic-iterations", "1",
                        "--env.lookahead-steps", "5", "15", *TINY)
    assert code == 0, text
    assert "its first layer widened by 144 zero-weight inputs for --env.lookahead-steps 5 15" in text
    ckpt = _load(d / "checkpoint.pt")
    assert ckpt["config"]["env"]["lookahead_steps"] == [5, 15]
    # the critic-only iteration leaves the actor as widened: the old columns as they were, zeros for the new
    w_old, w_new = src["actor_critic"]["actor.0.weight"], ckpt["runner"]["ppo"]["actor_critic"]["actor.0.weight"]
    d_old = observation_size(24)
    assert w_old.shape[1] == d_old and w_new.shape[1] == d_old + 144
    assert torch.equal(w_new[:, :d_old], w_old) and not w_new[:, d_old:].any()
    # the normaliser's statistics of the new columns start from the reset observations (heights about the root:
    # the z components' mean is well below 0, not the identity's 0) and the old ones moved on by one update
    norm = ckpt["runner"]["ppo"]["normalizer"]
    assert norm["mean"].shape == (d_old + 144,) and norm["count"] > src["normalizer"]["count"]
    z = norm["mean"][d_old:].reshape(2, 24, 3)[..., 2]
    assert (z[:, 10:12] < -0.5).all()  # the feet (SMPL bodies 10, 11) are far below the pelvis
    assert not torch.equal(norm["var"][d_old:], torch.ones(144, dtype=norm["var"].dtype))
    # refine builds the env the policy's config names and takes its observations
    policy = load_policy(d / "checkpoint.pt")
    assert policy.observation_size == d_old + 144
    clip = refine_motions(read_inputs([SAMPLE]), policy, device="cpu", workers=1).clips[0]
    assert clip.simulated_frames > 1 and clip.refined_joints.shape[1:] == (24, 3)
    # a policy with lookahead does not start a run whose columns would mean other frames
    code, text = _train("--motions", SAMPLE, "--out", str(tmp_path / "other"), "--iterations", "0", "--init",
                        str(d / "checkpoint.pt"), "--env.lookahead-steps", "3", "10", *TINY)
    assert code == 2 and "trained with --env.lookahead-steps 5 15, not 3 10" in capsys.readouterr().err


def test_widened_inputs_keep_the_actions_for_any_new_value():
    from morph_warp.pipeline.train import widened_inputs
    from morph_warp.rl.models import mlp
    from morph_warp.rl.normalizer import RunningNormalizer

    torch.manual_seed(0)
    old, new = mlp(10, (16,), 3, 0.01), mlp(14, (16,), 3, 0.01)
    norm_old, norm_new = RunningNormalizer(10), RunningNormalizer(14)
    norm_old.update(torch.randn(50, 10) * 3 + 1)
    actor, norm = widened_inputs(old.state_dict(), norm_old.state_dict(), 4)
    new.load_state_dict(actor)
    norm_new.load_state_dict(norm)
    x = torch.randn(5, 10)
    wide = torch.cat([x, 100 * torch.randn(5, 4)], dim=1)
    torch.testing.assert_close(new(norm_new(wide)), old(norm_old(x)))
    assert torch.equal(norm["var"][10:], torch.ones(4, dtype=norm["var"].dtype)) and not norm["mean"][10:].any()
    assert old.state_dict()["0.weight"].shape == (16, 10)  # the input dicts are not changed
    # with a sample, the new columns start at its statistics; the old ones and the count stay
    sample = torch.randn(30, 4, dtype=torch.float64) * 2 + 5
    _, norm = widened_inputs(old.state_dict(), norm_old.state_dict(), 4, sample=sample)
    torch.testing.assert_close(norm["mean"][10:], sample.mean(0))
    torch.testing.assert_close(norm["var"][10:], sample.var(0, unbiased=False))
    torch.testing.assert_close(norm["mean"][:10], norm_old.mean)
    torch.testing.assert_close(norm["count"], norm_old.count)


def test_init_trains_only_the_critic_first(first_run, tmp_path):
    src = _load(first_run["dir"] / "checkpoint.pt")["runner"]["ppo"]["actor_critic"]
    d = tmp_path / "run"
    code, text = _train("--motions", SAMPLE, "--out", str(d), "--iterations", "1", "--init",
                        str(first_run["dir"] / "checkpoint.pt"), "--init-critic-iterations", "1", *TINY)
    assert code == 0, text
    assert "iterations 1-1: only the critic is trained" in text
    new = _load(d / "checkpoint.pt")["runner"]["ppo"]["actor_critic"]
    assert all(torch.equal(new[k], v) for k, v in src.items() if k.startswith("actor."))
    assert not all(torch.equal(new[k], v) for k, v in src.items() if k.startswith("critic."))
    assert _history(d)[0]["approx_kl"] == 0.0


def test_motion_weights_scale_the_draws_per_path_and_are_saved(tmp_path):
    d = tmp_path / "run"
    code, text = _train("--motions", SAMPLE, SAMPLE, "--motion-weights", "3", "1", "--out", str(d), "--iterations", "0",
                        *TINY)
    assert code == 0, text
    assert "clip draws scaled by --motion-weights: 3 x 1 clips, 1 x 1 clips" in text
    assert _load(d / "checkpoint.pt")["config"]["motion_weights"] == [3.0, 1.0]


def test_motion_weights_follow_each_path_into_its_directory(tmp_path):
    from morph_warp.cli.train_cmd import expand_weighted_motions
    from morph_warp.pipeline.train import clip_sampling_scale

    folder = tmp_path / "set"
    folder.mkdir()
    for name in ("a.npy", "b.npy"):
        shutil.copy(SAMPLE, folder / name)
    got = expand_weighted_motions([str(folder), SAMPLE], [2.0, 0.5])
    assert got == {"motions": [str(folder / "a.npy"), str(folder / "b.npy"), SAMPLE], "motion_weights": [2.0, 2.0, 0.5]}
    assert expand_weighted_motions([str(folder)]) == {"motions": [str(folder / "a.npy"), str(folder / "b.npy")]}
    # clips map to their file's weight; equal weights (or none) are the unscaled draw
    np.testing.assert_array_equal(clip_sampling_scale([2.0, 0.5], [0, 0, 1, 1, 1]), [2.0, 2.0, 0.5, 0.5, 0.5])
    assert clip_sampling_scale([], [0, 0]) is None and clip_sampling_scale([4.0, 4.0], [0, 1]) is None


def test_init_default_is_the_bundled_policy(tmp_path):
    from morph_warp.pipeline.policy import bundled_checkpoint

    d = tmp_path / "run"
    code, text = _train("--motions", SAMPLE, "--out", str(d), "--iterations", "0", "--init", "default",
                        "--worlds", "4", "--vae.epochs", "1", "--vae.min-steps", "0", "--vae.hidden", "32")
    assert code == 0, text
    bundled = _load(bundled_checkpoint())
    ckpt = _load(d / "checkpoint.pt")
    assert ckpt["config"]["init"] == "default"
    saved = {k: v for k, v in bundled["config"]["env"].items() if k != "world_count"}
    assert {k: ckpt["config"]["env"][k] for k in saved} == saved  # fields newer than the file keep their defaults
    for k, v in bundled["runner"]["ppo"]["actor_critic"].items():
        assert torch.equal(ckpt["runner"]["ppo"]["actor_critic"][k], v), k


@pytest.mark.parametrize("extra, problem", [
    (["--resume"], "--init"),
    (["--ppo.actor-hidden", "32"], "--ppo.actor-hidden"),
])
def test_init_refuses_resume_and_networks_that_do_not_fit(first_run, tmp_path, capsys, extra, problem):
    d = tmp_path / "run"
    argv = ["train", "--motions", SAMPLE, "--out", str(d), "--iterations", "1", "--worlds", "4",
            "--init", str(first_run["dir"] / "checkpoint.pt"), *extra]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("morph-warp train: error:") and problem in err and "\n" not in err
    assert not (d / "checkpoint.pt").exists() and not d.exists()


def _last_iteration(d: Path) -> int:
    try:
        return max(int(json.loads(line)["iteration"]) for line in (d / "history.jsonl").read_text().splitlines())
    except (FileNotFoundError, ValueError, json.JSONDecodeError):
        return 0


def test_sigkill_then_resume_then_sigint(tmp_path):
    d = tmp_path / "run"
    args = ["--motions", SAMPLE, "--out", str(d), "--minutes", "10", *TINY]
    proc = spawn_train(args, tmp_path / "kill.log")
    wait_until(lambda: (d / "checkpoint.pt").exists(), proc, tmp_path / "kill.log")
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    killed_at = _load(d / "checkpoint.pt")["iteration"]
    assert killed_at >= 1

    # resumed (a new process), then stopped with Ctrl-C once it is past the killed run's checkpoint
    proc = spawn_train(args + ["--resume"], tmp_path / "int.log")
    wait_until(lambda: _last_iteration(d) > killed_at, proc, tmp_path / "int.log")
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=120) == 130, (tmp_path / "int.log").read_text()
    text = (tmp_path / "int.log").read_text()
    assert f"at iteration {killed_at}" in text and "interrupted at iteration" in text
    ckpt = _load(d / "checkpoint.pt")
    history = _history(d)
    assert [r["iteration"] for r in history] == list(range(1, ckpt["iteration"] + 1))
    assert ckpt["iteration"] > killed_at and ckpt["env_steps"] == ckpt["iteration"] * STEPS_PER_ITERATION
    assert json.loads((d / "metrics.json").read_text())["interrupted"] is True
    assert not [p.name for p in d.iterdir() if p.name.startswith(".")], "no temporary files left behind"


def test_rrd_reads_back_with_the_expected_entities(first_run):
    from rerun.chunk import RrdReader

    chunks = RrdReader(first_run["rrd"]).store().stream().to_chunks()
    paths = {c.entity_path for c in chunks}
    for w in (0, 1):
        for leaf in ("reference/joints", "reference/bones", "simulated/joints", "simulated/bones", "simulated/contacts",
                     "reward/rot", "reward/pos", "reward/vel", "reward/angvel", "reward/energy", "reward/prior",
                     "reward/total", "mpjpe_mm"):
            assert f"/world_{w}/{leaf}" in paths, leaf
    assert "/world_2/simulated/joints" not in paths  # --rerun-worlds 2 of 4
    joints = [c for c in chunks if c.entity_path == "/world_0/simulated/joints"]
    assert sum(c.num_rows for c in joints) == 10
    positions = joints[0].to_record_batch().column("Points3D:positions").to_pylist()
    assert all(len(row) == 24 for row in positions)
    assert all("step" in c.timeline_names for c in joints)


def _standing_body_q(frames: int, lift_m: float) -> np.ndarray:
    from morph_warp.motion import quat
    from morph_warp.motion.body_shapes import smpl_body_shapes
    from morph_warp.motion.kinematics import forward_kinematics
    from morph_warp.motion.surface import lowest_height

    root = np.tile([0.0, 0.0, 1.0], (frames, 1))
    rot = quat.identity((frames, 24))
    g, p = forward_kinematics(rot, root)
    body_q = np.concatenate([p, g], -1)
    body_q[..., 2] -= lowest_height(smpl_body_shapes(), body_q)[:, None] - lift_m
    return body_q


def test_write_rrd_from_arrays_marks_foot_contacts(tmp_path):
    from rerun.chunk import RrdReader

    from morph_warp.motion.skeleton import smpl_skeleton
    from morph_warp.pipeline.recording import RolloutTrace, write_rrd

    t = 6
    on_floor, lifted = _standing_body_q(t, 0.0), _standing_body_q(t, 0.10)
    sim = np.stack([on_floor, lifted], 1).astype(np.float32)  # world 0 stands, world 5 hovers 10 cm up
    trace = RolloutTrace(reference_pos=sim[..., :3].copy(), simulated_body_q=sim, rewards=np.zeros((t, 2, 2), np.float32),
                         reward_names=("pos", "total"), mpjpe_mm=np.zeros((t, 2), np.float32), world_ids=(0, 5),
                         parents=smpl_skeleton().parents, fps=30.0)
    write_rrd(trace, tmp_path / "a.rrd")
    chunks = RrdReader(tmp_path / "a.rrd").store().stream().to_chunks()

    def rows(entity):
        return [r for c in chunks if c.entity_path == entity for r in c.to_record_batch().column("Points3D:positions").to_pylist()]

    standing, hovering = rows("/world_0/simulated/contacts"), rows("/world_5/simulated/contacts")
    assert len(standing) == len(hovering) == t
    assert all(len(r) == 4 for r in standing) and all(len(r) == 0 for r in hovering)
    assert np.allclose(np.array(standing)[..., 2], 0.0, atol=1e-5)
    bones = [c for c in chunks if c.entity_path == "/world_0/reference/bones"][0]
    assert len(bones.to_record_batch().column("LineStrips3D:strips").to_pylist()[0]) == 23


def test_checkpoint_write_is_atomic_and_keeps_the_previous(tmp_path, monkeypatch):
    from morph_warp.pipeline import checkpoint as ck

    def payload(i):
        return {"format": ck.FORMAT, "format_version": ck.FORMAT_VERSION, "iteration": i, "w": np.arange(3.0) * i}

    ck.save_checkpoint(tmp_path, payload(1))
    ck.save_checkpoint(tmp_path, payload(2))
    assert ck.load_checkpoint(tmp_path / "checkpoint.pt")["iteration"] == 2
    assert ck.load_checkpoint(tmp_path / "checkpoint.prev.pt")["iteration"] == 1
    torch.testing.assert_close(_load(tmp_path / "checkpoint.pt")["w"], torch.arange(3.0, dtype=torch.float64) * 2)
    with pytest.raises(TypeError):
        ck.save_checkpoint(tmp_path, {**payload(3), "bad": object()})

    def half_write(obj, fh):
        fh.write(b"PK\x03\x04 truncated")
        raise OSError("disk full")

    monkeypatch.setattr(ck.torch, "save", half_write)
    with pytest.raises(OSError, match="disk full"):
        ck.save_checkpoint(tmp_path, payload(3))
    assert ck.load_checkpoint(tmp_path / "checkpoint.pt")["iteration"] == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint.prev.pt", "checkpoint.pt"]
    # an unreadable checkpoint.pt falls back to the previous one
    (tmp_path / "checkpoint.pt").write_bytes(b"garbage")
    data, path = ck.load_latest(tmp_path)
    assert data["iteration"] == 1 and path.name == "checkpoint.prev.pt"


def test_curves_png_from_a_history_with_gaps(tmp_path):
    import matplotlib.image

    from morph_warp.pipeline.curves import plot_curves

    history = [{"iteration": i, "env_steps": 100 * i, "reward/rot": 0.1 * i, "reward/prior": 0.3, "mpjpe_mm": 50.0 - i,
                "success_rate": None if i == 1 else 0.5, "steps_per_s": 1e3} for i in range(1, 6)]
    plot_curves(history, tmp_path / "c.png")
    img = matplotlib.image.imread(tmp_path / "c.png")
    assert img.shape[:2] == (800, 1500)
    with pytest.raises(ValueError):
        plot_curves([], tmp_path / "d.png")
    # the evaluations from frame 0 are drawn beside the training episodes' success and MPJPE
    for row in history[1::2]:
        row.update({"eval/completed": 0.25, "eval/survived": 0.6, "eval/mpjpe_mm": 80.0})
    plot_curves(history, tmp_path / "e.png")
    assert not np.array_equal(matplotlib.image.imread(tmp_path / "e.png"), img)
    # a panel with nothing to draw (no episode ended, no evaluation yet) gets no legend, and no matplotlib warning
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        plot_curves([{"iteration": 1, "env_steps": 32, "reward/rot": 0.2, "success_rate": None, "mpjpe_mm": 90.0,
                      "steps_per_s": 50.0}], tmp_path / "f.png")


def test_help_lists_config_flags_with_their_docs(capsys):
    with pytest.raises(SystemExit) as info:
        main(["train", "--help"])
    assert info.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    for flag in ("--motions", "--out", "--device", "--worlds", "--iterations", "--minutes", "--resume", "--rerun", "--seed",
                 "--checkpoint-every", "--w-prior", "--env.k-pos", "--env.max-mpjpe-m", "--no-env.hard-negative",
                 "--ppo.learning-rate", "--ppo.actor-hidden", "--ppo.desired-kl", "--vae.epochs", "--vae.beta"):
        assert flag in text, flag
    assert "--env.seed" not in text and "--env.auto-reset" not in text
    assert "Adam learning rate (the paper's: 4e-5)" in text and "(default: 0.0001)" in text


def test_building_the_parser_imports_no_torch_or_warp():
    code = "import sys; from morph_warp.cli.main import build_parser; build_parser(); print('torch' in sys.modules, 'warp' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]


def test_config_flags_round_trip():
    import argparse

    from morph_warp.cli.config_args import add_dataclass_arguments, overrides_from_args
    from morph_warp.pipeline.config_dicts import config_from_dict, config_to_dict
    from morph_warp.pipeline.train import TrainConfig

    p = argparse.ArgumentParser()
    paths = add_dataclass_arguments(p, TrainConfig, aliases={"env.world_count": ["--worlds"]})
    args = p.parse_args(["--motions", "a", "b", "--out", "o", "--worlds", "7", "--ppo.desired-kl", "0.01", "--ppo.actor-hidden",
                         "8", "4", "--no-env.hard-negative", "--env.solver-options", '{"iterations": 3}', "--rerun", "none"])
    over = overrides_from_args(args, paths)
    assert over == {"motions": ["a", "b"], "out": "o", "rerun": None,
                    "env": {"world_count": 7, "hard_negative": False, "solver_options": {"iterations": 3}},
                    "ppo": {"desired_kl": 0.01, "actor_hidden": [8, 4]}}
    cfg = config_from_dict(TrainConfig, None, over)
    assert cfg.motions == ("a", "b") and cfg.ppo.actor_hidden == (8, 4) and cfg.env.world_count == 7 and cfg.ppo.epochs == 5
    assert config_from_dict(TrainConfig, config_to_dict(cfg)) == cfg
    with pytest.raises(SystemExit):
        p.parse_args(["--motions", "a", "--out", "o", "--ppo.epochs", "two"])


def test_world_count_defaults_by_device_and_a_resumed_run_keeps_its_own(first_run):
    from morph_warp.pipeline.train import DEFAULT_WORLDS, resolve_config

    base = {"motions": [SAMPLE], "out": "o", "iterations": 1}
    assert resolve_config(base).env.world_count == DEFAULT_WORLDS["cpu"] == 64
    assert resolve_config({**base, "device": "cuda:1"}).env.world_count == DEFAULT_WORLDS["cuda"] == 4096
    assert resolve_config({**base, "env": {"world_count": 7, "k_pos": 3.0}}).env.world_count == 7
    # --init takes the policy's env config, but not the world count of the machine it was trained on
    init = resolve_config({**base, "init": str(first_run["dir"] / "checkpoint.pt")})
    assert init.env.world_count == 64 and init.ppo.actor_hidden == (64, 64)
    resumed = resolve_config({**base, "out": str(first_run["dir"]), "resume": True, "device": "cuda"})
    assert resumed.env.world_count == 4  # the count it was trained with (TINY), whatever the device now


@pytest.mark.parametrize("argv, problem", [
    (["--motions", "missing.npy", "--iterations", "1"], "no such file"),
    (["--motions", SAMPLE], "--iterations"),
    (["--motions", SAMPLE, "--iterations", "1", "--resume"], "no checkpoint to resume from"),
    (["--motions", SAMPLE, "--iterations", "1", "--rerun", "x.mp4"], ".rrd"),
    (["--motions", SAMPLE, "--iterations", "1", "--env.gains", "soft"], "--env.gains"),
    (["--motions", SAMPLE, "--iterations", "1", "--init", "missing.pt"], "no such checkpoint file"),
    (["--motions", SAMPLE, "--iterations", "1", "--motion-weights", "1", "2"], "one weight per --motions path"),
    (["--motions", SAMPLE, "--iterations", "1", "--motion-weights", "0"], "finite numbers > 0"),
])
def test_bad_input_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys, argv, problem):
    out = tmp_path / "never"
    assert main(["train", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("morph-warp train: error:") and problem in err and "\n" not in err
    assert not out.exists()


def test_fresh_run_refuses_to_overwrite_a_checkpoint(tmp_path, capsys):
    (tmp_path / "checkpoint.pt").write_bytes(b"x")
    assert main(["train", "--motions", SAMPLE, "--out", str(tmp_path), "--iterations", "1"]) == 2
    assert "--resume" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint.pt"]


def test_view_refuses_a_missing_file_and_finds_the_viewer(tmp_path, capsys):
    from morph_warp.cli.view_cmd import viewer_command

    assert main(["view", str(tmp_path / "none.rrd")]) == 2
    assert "no such file" in capsys.readouterr().err
    cmd = viewer_command(tmp_path / "x.rrd")
    assert cmd[-1] == str(tmp_path / "x.rrd")
    assert Path(cmd[0]).name.startswith("rerun") or cmd[1:3] == ["-m", "rerun"]


def test_a_tuple_flag_that_defaults_to_empty_takes_none_for_empty():
    import argparse

    from morph_warp.cli.config_args import add_dataclass_arguments, overrides_from_args
    from morph_warp.pipeline.config_dicts import config_from_dict
    from morph_warp.pipeline.train import TrainConfig

    p = argparse.ArgumentParser()
    paths = add_dataclass_arguments(p, TrainConfig)
    base = ["--motions", "a", "--out", "o"]
    over = overrides_from_args(p.parse_args(base + ["--env.contact-solimp", "none"]), paths)
    assert over["env"] == {"contact_solimp": []}
    assert config_from_dict(TrainConfig, {"env": {"contact_solimp": [0.9, 0.95, 0.001]}}, over).env.contact_solimp == ()
    over = overrides_from_args(p.parse_args(base + ["--env.contact-solimp", "0.9", "0.95", "0.001"]), paths)
    assert over["env"] == {"contact_solimp": [0.9, 0.95, 0.001]}
    for bad in (["--env.contact-solimp", "0.9", "none"], ["--ppo.actor-hidden", "none"]):  # not alone; not empty by default
        with pytest.raises(SystemExit):
            p.parse_args(base + bad)


def test_train_refuses_none_among_values_in_one_line(tmp_path, capsys):
    argv = ["train", "--motions", SAMPLE, "--out", str(tmp_path / "run"), "--iterations", "1",
            "--env.contact-solimp", "0.9", "none"]
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "--env.contact-solimp: 'none' stands alone" in err
    assert not (tmp_path / "run").exists()
