"""``morph-warp loop`` on CPU: a tiny 2-round loop of the built-in generator end to end (every artifact of
every round, rounds chained through their weights, resume), an external generator through command
templates, and bad settings."""

import json
import sys
import textwrap

import numpy as np
import pytest
from _cli import run_cli


TINY_REFINER = ["--worlds", "4", "--ppo.steps-per-env", "8", "--ppo.minibatches", "2", "--ppo.epochs", "2",
                "--ppo.actor-hidden", "64", "64", "--ppo.critic-hidden", "64", "64",
                "--vae.epochs", "1", "--vae.min-steps", "0", "--vae.hidden", "32", "--vae.latent-dim", "8"]
TINY_MODEL_FLAGS = ["--model.width", "32", "--model.layers", "1", "--model.heads", "2", "--model.ff", "64",
                    "--model.text-buckets", "64", "--model.diffusion-steps", "20", "--model.sample-steps", "5"]
SAMPLES, HELDOUT = 4, 2
ROUND_FILES = ("conditions.txt", "samples.npz", "refiner/checkpoint.pt", "refiner/history.jsonl", "refiner/metrics.json",
               "refiner/curves.png", "refined.npz", "refine.json", "humanml3d/all.txt", "heldout_before.npz",
               "heldout_before.json", "generator.pt", "heldout_after.npz", "heldout_after.json", "round.json")


pytestmark = pytest.mark.usefixtures("one_torch_thread")


_run = run_cli


def _loop_args(out, *extra):
    return ["loop", "--out", str(out), "--samples", str(SAMPLES), "--heldout", str(HELDOUT),
            "--refiner-iterations", "1", "--finetune.epochs", "2", "--finetune.batch-size", "2", "--batch", "8",
            *TINY_REFINER, *extra]


@pytest.fixture(scope="module")
def loop_run(tmp_path_factory):
    """A tiny pretrained generator, then ``loop --rounds 2`` from it."""
    root = tmp_path_factory.mktemp("loop")
    code, out, err = _run("generator", "pretrain", "--out", str(root / "g.pt"), "--clips", "24", "--holdout", "4",
                          "--steps", "20", "--batch-size", "8", *TINY_MODEL_FLAGS)
    assert code == 0, err
    code, out, err = _run(*_loop_args(root / "run", "--rounds", "2", "--generator", str(root / "g.pt")))
    assert code == 0, err
    return {"root": root, "dir": root / "run", "stdout": out, "generator": root / "g.pt"}


def test_every_artifact_of_every_round_is_written(loop_run):
    from morph_warp.generator.builtin import BuiltinGenerator
    from morph_warp.motion.formats import read_motions
    from morph_warp.motion.formats.refined import read_refined
    from morph_warp.pipeline.checkpoint import load_checkpoint

    d = loop_run["dir"]
    for k in (1, 2):
        rd = d / f"round_{k}"
        missing = [f for f in ROUND_FILES if not (rd / f).is_file()]
        assert not missing, (k, missing)
        prompts = (rd / "conditions.txt").read_text().splitlines()
        samples = read_motions(rd / "samples.npz")
        assert len(prompts) == SAMPLES and [m.condition for m in samples] == prompts
        assert all(m.joints.shape == (80, 22, 3) and m.name.startswith(f"r{k}_") for m in samples)
        assert load_checkpoint(rd / "refiner" / "checkpoint.pt")["iteration"] == k  # one iteration per round, continued
        refined = read_refined(rd / "refined.npz")
        assert [c.condition for c in refined.clips] == prompts
        assert len(read_refined(rd / "heldout_before.npz").clips) == HELDOUT
        assert len(read_refined(rd / "heldout_after.npz").clips) == HELDOUT
        assert len(list((rd / "humanml3d" / "new_joints").glob("*.npy"))) == SAMPLES
        assert json.loads((rd / "refine.json").read_text())["summary"]["clips"] == SAMPLES
        tuned = BuiltinGenerator.load(rd / "generator.pt")
        assert [h["stage"] for h in tuned.history] == ["pretrain"] + ["finetune"] * k
        row = json.loads((rd / "round.json").read_text())
        assert row["round"] == k and row["finetune"]["clips"] == SAMPLES and row["finetune_pairs"] == SAMPLES
        for key in ("heldout_before", "heldout_after"):
            ev = row[key]
            assert ev["clips"] == HELDOUT and 0.0 <= ev["ifr"] <= 1.0
            for metric in ("penetrate_mm", "float_mm", "skate_mm", "pfc"):
                assert np.isfinite(ev["generator"][metric]) and np.isfinite(ev["refined"][metric])
    summary = json.loads((d / "loop.json").read_text())
    assert [r["round"] for r in summary["rounds"]] == [1, 2] and len(summary["heldout_conditions"]) == HELDOUT
    assert (d / "loop.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (d / "loop.png").stat().st_size > 20_000
    table = loop_run["stdout"]
    assert "Penetrate mm" in table and "IFR" in table and "fine-tuned" in table


def test_rounds_start_from_the_previous_weights(loop_run):
    from morph_warp.generator.builtin import BuiltinGenerator

    d = loop_run["dir"]
    r1, r2 = (json.loads((d / f"round_{k}" / "round.json").read_text()) for k in (1, 2))
    assert r1["generator_in"] == str(loop_run["generator"])
    assert r2["generator_in"] == r1["generator_out"] == str(d / "round_1" / "generator.pt")
    assert r2["refiner"]["start_iteration"] == 1 and r2["refiner"]["iteration"] == 2
    # the same held-out prompts and seed: round 2's input generator is round 1's fine-tuned one
    assert r2["heldout_before"]["generator"] == r1["heldout_after"]["generator"]
    # fine-tuning changed the weights
    g0, g1 = BuiltinGenerator.load(loop_run["generator"]), BuiltinGenerator.load(d / "round_1" / "generator.pt")
    diffs = [float((a - b).detach().abs().max()) for a, b in zip(g0.model.parameters(), g1.model.parameters())]
    assert max(diffs) > 0
    # held-out prompts are not training prompts of any round
    held = set(json.loads((d / "loop.json").read_text())["heldout_conditions"])
    for k in (1, 2):
        assert not held & set((d / f"round_{k}" / "conditions.txt").read_text().splitlines())


def test_resume_keeps_finished_rounds_and_adds_one(loop_run):
    d = loop_run["dir"]
    stamp = (d / "round_1" / "round.json").stat().st_mtime_ns, (d / "round_2" / "round.json").stat().st_mtime_ns
    code, out, err = _run(*_loop_args(d, "--rounds", "2", "--generator", str(loop_run["generator"])))
    assert code == 2 and "pass --resume" in err
    code, out, err = _run(*_loop_args(d, "--rounds", "3", "--generator", str(loop_run["generator"]), "--resume"))
    assert code == 0, err
    assert "round 1: finished earlier" in out and "round 2: finished earlier" in out
    assert stamp == ((d / "round_1" / "round.json").stat().st_mtime_ns, (d / "round_2" / "round.json").stat().st_mtime_ns)
    r3 = json.loads((d / "round_3" / "round.json").read_text())
    assert r3["generator_in"] == str(d / "round_2" / "generator.pt") and r3["refiner"]["start_iteration"] == 2
    assert [r["round"] for r in json.loads((d / "loop.json").read_text())["rounds"]] == [1, 2, 3]
    # an unfinished round (no round.json) is redone from its samples and its trained refiner
    samples = (d / "round_3" / "samples.npz").read_bytes()
    (d / "round_3" / "round.json").unlink()
    code, out, err = _run(*_loop_args(d, "--rounds", "3", "--generator", str(loop_run["generator"]), "--resume"))
    assert code == 0, err
    assert f"round 3: {SAMPLES} samples from" in out and "refiner at iteration 3 (target 3): no training" in out
    assert (d / "round_3" / "samples.npz").read_bytes() == samples
    redone = json.loads((d / "round_3" / "round.json").read_text())
    assert redone["refiner"]["trained"] is False and redone["heldout_after"] == r3["heldout_after"]


SAMPLER = textwrap.dedent('''
    """Stand-in external generator: a standing pose (HumanML3D joints, Y-up) per prompt; weights = a height offset."""
    import pathlib, sys, numpy as np
    prompts, out, pose, rnd = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2]), np.load(sys.argv[3]), int(sys.argv[4])
    for i, _ in enumerate(prompts.read_text(encoding="utf-8").splitlines()):
        np.save(out / f"{i:04d}.npy", (pose + np.float32([0.0, 0.01 * rnd, 0.0])).astype(np.float32))
''')
FINETUNER = textwrap.dedent('''
    """Stand-in external fine-tuning script: records what it was given."""
    import json, pathlib, sys
    data, rnd, log = pathlib.Path(sys.argv[1]), int(sys.argv[2]), pathlib.Path(sys.argv[3])
    names = (data / "all.txt").read_text().split()
    texts = [(data / "texts" / f"{n}.txt").read_text().split("#")[0] for n in names]
    log.write_text(json.dumps({"round": rnd, "names": names, "texts": texts,
                               "joints": [p.name for p in sorted((data / "new_joints").glob("*.npy"))]}))
''')


def standing_yup(frames: int) -> np.ndarray:
    """(frames, 22, 3) float32 rest-pose joints, Y-up metres, feet near y = 0."""
    from morph_warp.motion.frames import zup_to_yup
    from morph_warp.motion.skeleton import smpl_skeleton

    rest = smpl_skeleton().rest_positions()[:22]
    rest[:, 2] -= rest[:, 2].min() - 0.05
    return np.tile(zup_to_yup(rest)[None], (frames, 1, 1)).astype(np.float32)


def test_external_generator_through_command_templates(tmp_path):
    from morph_warp.motion.formats import read_motions

    (tmp_path / "sample.py").write_text(SAMPLER)
    (tmp_path / "finetune.py").write_text(FINETUNER)
    np.save(tmp_path / "pose.npy", standing_yup(40))
    py = sys.executable
    gen_cmd = f'"{py}" "{tmp_path / "sample.py"}" {{prompts}} {{out}} "{tmp_path / "pose.npy"}" {{round}}'
    ft_cmd = f'"{py}" "{tmp_path / "finetune.py"}" {{data}} {{round}} "{tmp_path / "ft.json"}"'
    code, out, err = _run(*_loop_args(tmp_path / "run", "--rounds", "1", "--generator-cmd", gen_cmd,
                                      "--finetune-cmd", ft_cmd))
    assert code == 0, err
    rd = tmp_path / "run" / "round_1"
    row = json.loads((rd / "round.json").read_text())
    assert row["generator_round"] == 1 and row["finetune"]["command"][-2] == "1"
    record = json.loads((tmp_path / "ft.json").read_text())
    prompts = (rd / "conditions.txt").read_text().splitlines()
    assert record["round"] == 1 and record["texts"] == prompts and len(record["joints"]) == SAMPLES
    # samples come from the script (round 0 weights), the held-out after fine-tuning from round 1's
    samples = read_motions(rd / "samples.npz")
    assert [m.condition for m in samples] == prompts and samples[0].joints.shape == (40, 22, 3)
    from morph_warp.motion.formats.refined import read_refined

    before = read_refined(rd / "heldout_before.npz").clips[0].input_joints
    after = read_refined(rd / "heldout_after.npz").clips[0].input_joints
    np.testing.assert_allclose(after[..., 2] - before[..., 2], 0.01, atol=1e-5)


def test_control_arm_is_the_same_finetuning_without_refinement(loop_run, tmp_path):
    """With --tau 0 no refined clip is selected, so the selected set is the samples as generated: the control
    generator (fine-tuned on the unrefined samples) must then equal the round's fine-tuned generator."""
    from morph_warp.generator.builtin import BuiltinGenerator
    from morph_warp.motion.formats.refined import read_refined

    d = tmp_path / "run"
    code, out, err = _run(*_loop_args(d, "--rounds", "1", "--generator", str(loop_run["generator"]), "--tau", "0",
                                      "--control"))
    assert code == 0, err
    rd = d / "round_1"
    assert len(read_refined(rd / "heldout_control.npz").clips) == HELDOUT
    assert (rd / "heldout_control.json").is_file()
    main, control = BuiltinGenerator.load(rd / "generator.pt"), BuiltinGenerator.load(rd / "generator_control.pt")
    assert [h["stage"] for h in control.history] == ["pretrain", "finetune"]
    for a, b in zip(main.model.parameters(), control.model.parameters()):
        assert np.array_equal(a.detach().numpy(), b.detach().numpy())
    row = json.loads((rd / "round.json").read_text())
    assert row["heldout_control"]["generator"] == row["heldout_after"]["generator"]
    assert row["heldout_control"]["ifr"] == 1.0
    assert "control" in out


def test_refiner_init_from_an_exported_policy_starts_a_new_run(loop_run, tmp_path):
    """An exported policy (no critic, no optimiser: the bundled kind) cannot be resumed; round 1's refiner
    training starts a new run from its actor instead (train --init)."""
    import subprocess
    from pathlib import Path

    import torch

    slim = tmp_path / "slim.pt"
    script = Path(__file__).parents[1] / "scripts" / "export_policy.py"
    subprocess.run([sys.executable, str(script), str(loop_run["dir"] / "round_1" / "refiner" / "checkpoint.pt"), str(slim)],
                   check=True, capture_output=True)
    d = tmp_path / "run"
    code, out, err = _run(*_loop_args(d, "--rounds", "1", "--generator", str(loop_run["generator"]),
                                      "--refiner-init", str(slim)))
    assert code == 0, err
    row = json.loads((d / "round_1" / "round.json").read_text())
    assert row["refiner"]["trained"] and row["refiner"]["start_iteration"] == 0 and row["refiner"]["iteration"] == 1
    ckpt = torch.load(d / "round_1" / "refiner" / "checkpoint.pt", map_location="cpu", weights_only=True)
    assert ckpt["config"]["init"] == str(slim) and "optimizer" in ckpt["runner"]["ppo"]


@pytest.mark.parametrize("extra, problem", [
    (["--control", "--generator-cmd", "python s.py {prompts} {out}"], "--control: needs the built-in generator"),
    (["--finetune-cmd", "python t.py {data}"], "--finetune-cmd: needs --generator-cmd"),
    (["--refiner-iterations", "0"], "needs --refiner-init"),
    (["--generator-cmd", "python s.py {prompts}"], "--generator-cmd: the command needs {out}"),
    (["--finetune-set", "best"], "--finetune-set: expected selected or accepted"),
    (["--generator", "missing.pt"], "missing.pt: no such generator file"),
    (["--rounds", "0"], "--rounds: must be >= 1"),
])
def test_bad_settings_exit_2_before_writing(tmp_path, monkeypatch, extra, problem):
    monkeypatch.chdir(tmp_path)
    code, out, err = _run(*_loop_args(tmp_path / "run", *extra))
    assert code == 2, err
    assert problem in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()


def test_generator_finetune_command_reads_a_rounds_refine_output(loop_run, tmp_path):
    from morph_warp.generator.builtin import BuiltinGenerator
    from morph_warp.motion.formats.refined import read_refined

    refined = loop_run["dir"] / "round_1" / "refined.npz"
    accepted = sum(c.accepted for c in read_refined(refined).clips)
    code, out, err = _run("generator", "finetune", str(loop_run["generator"]), str(refined), "--out", str(tmp_path / "g.pt"),
                          "--finetune.epochs", "1")
    assert code == 0, err
    assert BuiltinGenerator.load(tmp_path / "g.pt").history[-1]["clips"] == SAMPLES  # the selected motions
    code, out, err = _run("generator", "finetune", str(loop_run["generator"]), str(refined), "--out",
                          str(tmp_path / "g2.pt"), "--accepted-only")
    if accepted:
        assert code == 0 and BuiltinGenerator.load(tmp_path / "g2.pt").history[-1]["clips"] == accepted
    else:  # a 1-iteration refiner accepts nothing
        assert code == 2 and "no clips to fine-tune on" in err and not (tmp_path / "g2.pt").exists()
