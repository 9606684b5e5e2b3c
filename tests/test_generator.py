"""The generator package on CPU: features, text tokens, the built-in diffusion generator (sampling,
pretraining, fine-tuning, save/load), procedural prompts, the external adapters (a real command run
through the template, a directory of outputs) and ``morph-warp generator``."""

import sys
import textwrap

import numpy as np
import pytest
from _cli import run_cli
import torch

from morph_warp.errors import InputError
from morph_warp.generator.builtin import BuiltinGenerator
from morph_warp.generator.features import FEATURE_DIM, canonical, decode, encode, heading
from morph_warp.generator.model import ModelConfig
from morph_warp.generator.pretrain import PretrainConfig, pretrain
from morph_warp.motion.procedural import generate_clip

# a generator small enough to pretrain in about a second on one core
TINY_MODEL = ModelConfig(width=32, layers=1, heads=2, ff=64, text_buckets=64, diffusion_steps=20, sample_steps=5)
TINY_MODEL_FLAGS = ["--model.width", "32", "--model.layers", "1", "--model.heads", "2", "--model.ff", "64",
                    "--model.text-buckets", "64", "--model.diffusion-steps", "20", "--model.sample-steps", "5"]


pytestmark = pytest.mark.usefixtures("one_torch_thread")


_run = run_cli


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A pretrained tiny generator (48 procedural clips with artifacts, 8 held out, 120 steps)."""
    path = tmp_path_factory.mktemp("gen") / "g.pt"
    cfg = PretrainConfig(out=str(path), clips=48, holdout=8, steps=120, batch_size=16, learning_rate=1e-3,
                         model=TINY_MODEL, seed=1)
    gen, record = pretrain(cfg, log=lambda line: None, show_progress=False)
    return {"gen": gen, "record": record, "path": path}


# ------------------------------------------------------------------------------------------ features


def _yaw(joints, angle, shift):
    c, s = np.cos(angle), np.sin(angle)
    r = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return joints @ r.T + np.asarray(shift)


def test_features_decode_to_the_canonical_clip_and_ignore_heading_and_position():
    m = generate_clip(3, 7, seconds=4.0, fps=20.0)
    f = encode(m.joints, m.fps)
    assert f.shape == (80, FEATURE_DIM) and f.dtype == np.float32
    back = decode(f, m.fps)
    assert back.shape == (80, 22, 3)
    np.testing.assert_allclose(back, canonical(m.joints[:, :22]), atol=1e-5)
    # the features do not see where the clip is or which way it faces; heights are kept
    moved = _yaw(m.joints.astype(np.float64), 1.1, (2.0, -3.0, 0.0))
    np.testing.assert_allclose(encode(moved, m.fps), f, atol=1e-4)
    np.testing.assert_allclose(back[..., 2], m.joints[:, :22, 2], atol=1e-6)
    assert abs(heading(back[:1])[0]) < 1e-5 and np.allclose(back[0, 0, :2], 0.0, atol=1e-6)


def test_features_reject_bad_shapes():
    with pytest.raises(ValueError):
        encode(np.zeros((1, 22, 3)), 20.0)
    with pytest.raises(ValueError):
        decode(np.zeros((5, FEATURE_DIM + 1)), 20.0)


def test_text_tokens_are_stable_hashed_words_and_pairs():
    from morph_warp.generator.text import token_ids, tokens

    assert tokens("A person walks forward.") == ["a", "person", "walks", "forward", "a person", "person walks",
                                                 "walks forward"]
    ids = token_ids(["a person walks", "", "A PERSON WALKS"], buckets=64)
    assert ids.shape == (3, 5) and ids.dtype == np.int64
    assert (ids[0] == ids[2]).all() and (ids[1] == 0).all()
    assert ids[0].min() >= 1 and ids[0].max() <= 64


# ------------------------------------------------------------------------------------------ built-in


def test_samples_have_the_window_shape_and_their_prompts(tiny):
    gen = tiny["gen"]
    prompts = ["a person walks forward", "someone jumps in place", "a man waves with the right hand"]
    motions = gen.sample(prompts, seed=4, batch=2)
    assert [m.condition for m in motions] == prompts
    assert [m.name for m in motions] == ["gen_000000", "gen_000001", "gen_000002"]
    for m in motions:
        assert m.joints.shape == (TINY_MODEL.frames, 22, 3) and m.fps == TINY_MODEL.fps
        assert m.rotations is None and np.isfinite(m.joints).all()
        assert np.allclose(m.joints[0, 0, :2], 0.0, atol=1e-5)
        # a body, not noise: pelvis somewhere near standing height, head above pelvis
        assert 0.3 < m.joints[:, 0, 2].mean() < 1.5
        assert (m.joints[:, 15, 2] > m.joints[:, 0, 2]).mean() > 0.9
    assert not np.allclose(motions[0].joints, motions[1].joints)


def test_pretraining_lowers_the_loss(tiny):
    rec = tiny["record"]
    assert rec["heldout_mse_after"] < 0.9 * rec["heldout_mse_before"]
    assert rec["train_loss_last"] < rec["train_loss_first"]
    assert rec["clips"] == 40 and rec["holdout"] == 8
    assert tiny["gen"].history[0]["stage"] == "pretrain"


def test_pretraining_set_carries_artifacts():
    from morph_warp.generator.pretrain import pretraining_set

    clips = pretraining_set(PretrainConfig(out="unused.pt", clips=20, seed=0))
    kinds = {a["name"] for m in clips for a in m.source.get("artifacts", [])}
    assert len(kinds) >= 4 and all(m.condition for m in clips)
    assert all(a == [] for a in (m.source.get("artifacts") for m in pretraining_set(
        PretrainConfig(out="unused.pt", clips=5, seed=0, artifacts="none"))))


def test_finetuning_lowers_the_mse_on_the_finetune_set(tiny):
    from morph_warp.generator.finetune import FinetuneConfig, finetune
    from morph_warp.generator.training import denoising_mse

    gen = tiny["gen"].copy()
    pairs = [generate_clip(50, i, seconds=4.0, fps=20.0) for i in range(8)]  # clean clips with their captions
    x0, tokens = gen.training_data(pairs)
    before = denoising_mse(gen, x0, tokens, seed=0)
    assert FinetuneConfig().learning_rate == 1e-5  # the paper's
    record = finetune(gen, pairs, FinetuneConfig(epochs=40, batch_size=8), log=lambda line: None, show_progress=False)
    assert record["steps"] == 40 and record["clips"] == 8 and record["mse_before"] == pytest.approx(before)
    assert record["mse_after"] < record["mse_before"]
    print(f"fine-tune MSE {record['mse_before']:.5f} -> {record['mse_after']:.5f}")
    assert denoising_mse(gen, x0, tokens, seed=0) == pytest.approx(record["mse_after"])
    # each clip is trained with its own condition
    from morph_warp.generator.text import token_ids

    for i, m in enumerate(pairs):
        own = token_ids([m.condition], gen.config.text_buckets)[0]
        assert (tokens[i, : len(own)].numpy() == own).all() and (tokens[i, len(own):] == 0).all()
    # the original generator is untouched
    assert denoising_mse(tiny["gen"], x0, tokens, seed=0) == pytest.approx(before)


def test_save_load_round_trip_gives_identical_samples(tiny, tmp_path):
    prompts = ["a person squats", "a figure runs fast"]
    loaded = BuiltinGenerator.load(tiny["path"])
    a = tiny["gen"].sample(prompts, seed=9)
    b = loaded.sample(prompts, seed=9)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.joints, y.joints)
    assert not np.array_equal(loaded.sample(prompts, seed=10)[0].joints, a[0].joints)
    # the file is plain for torch.load(weights_only=True) and the default model stays small
    data = torch.load(tiny["path"], weights_only=True)
    assert data["format"] == "morph-warp-generator" and data["history"][0]["stage"] == "pretrain"
    big = BuiltinGenerator(ModelConfig(), np.zeros(FEATURE_DIM), np.ones(FEATURE_DIM))
    size = big.save(tmp_path / "default.pt").stat().st_size
    assert size < 2_000_000, size
    assert not list(tmp_path.glob(".default.pt*"))  # no temporary left behind


def test_generators_follow_the_interface(tiny, sampler, tmp_path):
    from morph_warp.generator.external import CommandGenerator, DirectoryGenerator
    from morph_warp.generator.interface import FineTunable, Generator

    command = CommandGenerator(_template(sampler))
    directory = DirectoryGenerator(tmp_path)
    for gen in (tiny["gen"], command, directory):
        assert isinstance(gen, Generator)
    assert isinstance(tiny["gen"], FineTunable) and tiny["gen"].fine_tunable
    assert not command.fine_tunable and not directory.fine_tunable


def test_load_refuses_foreign_files(tmp_path):
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a zip archive at all")
    with pytest.raises(InputError, match="unreadable generator file"):
        BuiltinGenerator.load(junk)
    other = tmp_path / "other.pt"
    torch.save({"format": "something-else"}, other)
    with pytest.raises(InputError, match="not a morph-warp generator file"):
        BuiltinGenerator.load(other)
    with pytest.raises(InputError, match="no such generator file"):
        BuiltinGenerator.load(tmp_path / "missing.pt")


def test_procedural_conditions_are_the_generators_labels():
    from morph_warp.generator.conditions import procedural_conditions

    labels = procedural_conditions(5, seed=11, seconds=4.0)
    assert labels == [generate_clip(11, i, seconds=4.0, fps=20.0).condition for i in range(5)]
    skipped = procedural_conditions(5, seed=11, seconds=4.0, exclude={labels[0]})
    assert labels[0] not in skipped and skipped[:4] == [x for x in labels[1:] if x != labels[0]][:4]


# ------------------------------------------------------------------------------------------ external

SAMPLER = textwrap.dedent('''
    """A stand-in external generator: one HumanML3D joints file (Y-up) per prompt, the template pose raised by 1 cm per index."""
    import argparse, pathlib, numpy as np
    p = argparse.ArgumentParser()
    p.add_argument("--prompts"); p.add_argument("--out"); p.add_argument("--template"); p.add_argument("--seed", type=int)
    p.add_argument("--fail", action="store_true")
    a = p.parse_args()
    if a.fail:
        raise SystemExit("sampler: model weights not found")
    prompts = pathlib.Path(a.prompts).read_text(encoding="utf-8").splitlines()
    pose = np.load(a.template)
    for i, text in enumerate(prompts):
        clip = pose + np.array([0.0, 0.01 * i + 0.001 * a.seed, 0.0], np.float32)
        np.save(pathlib.Path(a.out) / f"{i:04d}.npy", clip.astype(np.float32))
''')


def standing_yup(frames: int = 30) -> np.ndarray:
    """(frames, 22, 3) float32 rest-pose joints, Y-up metres, feet near y = 0."""
    from morph_warp.motion.frames import zup_to_yup
    from morph_warp.motion.skeleton import smpl_skeleton

    rest = smpl_skeleton().rest_positions()[:22]
    rest[:, 2] -= rest[:, 2].min() - 0.05
    return np.tile(zup_to_yup(rest)[None], (frames, 1, 1)).astype(np.float32)


@pytest.fixture
def sampler(tmp_path):
    root = tmp_path / "my generator"  # a space in every path the command gets
    root.mkdir()
    script = root / "sample.py"
    script.write_text(SAMPLER)
    np.save(root / "pose.npy", standing_yup())
    return {"root": root, "script": script, "pose": root / "pose.npy"}


def _template(s, extra=""):
    return f'"{sys.executable}" "{s["script"]}" --prompts {{prompts}} --out {{out}} --template "{s["pose"]}" --seed {{seed}}{extra}'


def test_command_template_runs_a_real_script_and_pairs_its_files_with_the_prompts(sampler):
    from morph_warp.generator.external import CommandGenerator

    prompts = ["a person walks", "someone jumps; rm -rf ~", "a man `waves`"]
    gen = CommandGenerator(_template(sampler), workdir=sampler["root"] / "work dir")
    motions = gen.sample(prompts, seed=3, name_prefix="r1_")
    assert [m.condition for m in motions] == prompts
    assert [m.name for m in motions] == ["r1_000000", "r1_000001", "r1_000002"]
    base = standing_yup()
    for i, m in enumerate(motions):
        assert m.joints.shape == (30, 22, 3) and m.fps == 20.0
        # Y-up file height y -> our z; the script raised clip i by 1 cm per index plus 1 mm per seed unit
        np.testing.assert_allclose(m.joints[:, :, 2], base[:, :, 1] + 0.01 * i + 0.003, atol=1e-6)
    assert (sampler["root"] / "work dir" / "prompts.txt").read_text().splitlines() == prompts


def test_command_template_errors_are_one_line_input_errors(sampler):
    from morph_warp.generator.external import CommandGenerator, build_command

    with pytest.raises(InputError, match=r"exited with status 1: sampler: model weights not found"):
        CommandGenerator(_template(sampler, " --fail")).sample(["a person walks"])
    with pytest.raises(InputError, match=r"holds 1 clips for 2 prompts"):
        _two_prompts_one_file(sampler)
    with pytest.raises(InputError, match=r"unknown placeholder \{model\}"):
        CommandGenerator("python s.py --prompts {prompts} --out {out} --model {model}")
    with pytest.raises(InputError, match=r"needs \{out\}"):
        CommandGenerator("python s.py --prompts {prompts}")
    with pytest.raises(InputError, match="no such program"):
        CommandGenerator("/nonexistent/tool {prompts} {out}").sample(["x"])
    # values are filled into single arguments: a path with spaces and quotes stays one argument
    argv = build_command("tool --out {out} --n {count}", {"out": "/tmp/a b'; echo x", "count": 2,
                                                            "prompts": "p", "seed": 0, "round": 0},
                         required=frozenset({"out"}))
    assert argv == ["tool", "--out", "/tmp/a b'; echo x", "--n", "2"]


def _two_prompts_one_file(sampler):
    """A command that writes one clip whatever the prompts: the adapter refuses the count."""
    from morph_warp.generator.external import CommandGenerator

    one = sampler["root"] / "one.py"
    one.write_text("import sys, numpy as np, pathlib\n"
                   f"np.save(pathlib.Path(sys.argv[2]) / '0000.npy', np.load(r'{sampler['pose']}'))\n")
    CommandGenerator(f'"{sys.executable}" "{one}" {{prompts}} {{out}}').sample(["one", "two"])


def test_directory_of_outputs_reads_humanml3d_texts(tmp_path):
    from morph_warp.generator.external import DirectoryGenerator
    from morph_warp.pipeline.refine_outputs import caption_line

    (tmp_path / "new_joints").mkdir()
    (tmp_path / "texts").mkdir()
    for i, text in enumerate(["a person kicks", "someone bows"]):
        np.save(tmp_path / "new_joints" / f"{i:03d}.npy", standing_yup(12))
        (tmp_path / "texts" / f"{i:03d}.txt").write_text(caption_line(text) + "\n" + caption_line("second caption") + "\n")
    motions = DirectoryGenerator(tmp_path).sample()
    assert [m.condition for m in motions] == ["a person kicks", "someone bows"]
    paired = DirectoryGenerator(tmp_path).sample(["x", "y"], name_prefix="d_")
    assert [m.condition for m in paired] == ["x", "y"] and paired[0].source["file_condition"] == "a person kicks"
    assert [m.name for m in paired] == ["d_000000", "d_000001"]
    with pytest.raises(InputError, match="holds 2 clips for 1 prompts"):
        DirectoryGenerator(tmp_path).sample(["x"])
    with pytest.raises(InputError, match="no such directory"):
        DirectoryGenerator(tmp_path / "missing")


# ------------------------------------------------------------------------------------------------ CLI


def test_cli_pretrain_sample_finetune(tmp_path):
    g = tmp_path / "g.pt"
    code, out, err = _run("generator", "pretrain", "--out", str(g), "--clips", "12", "--holdout", "4", "--steps", "5",
                          "--batch-size", "4", *TINY_MODEL_FLAGS)
    assert code == 0, err
    assert "held-out denoising MSE" in out and g.is_file()
    prompts = tmp_path / "prompts.txt"
    prompts.write_text("# comment\na person walks forward\n\nsomeone jumps\n")
    code, out, err = _run("generator", "sample", str(g), str(tmp_path / "s.npz"), "--prompts", str(prompts),
                          "--seed", "2", "--humanml3d", str(tmp_path / "hml"))
    assert code == 0, err
    assert "Penetrate mm" in out and "2 clips" in out
    from morph_warp.motion.formats import read_motions

    clips = read_motions(tmp_path / "s.npz")
    assert [c.condition for c in clips] == ["a person walks forward", "someone jumps"]
    assert sorted(p.name for p in (tmp_path / "hml" / "new_joints").iterdir()) == ["gen_000000.npy", "gen_000001.npy"]
    code, out, err = _run("generator", "finetune", str(g), str(tmp_path / "s.npz"), "--out", str(tmp_path / "g2.pt"),
                          "--finetune.epochs", "2", "--finetune.learning-rate", "1e-4")
    assert code == 0, err
    tuned = BuiltinGenerator.load(tmp_path / "g2.pt")
    assert [h["stage"] for h in tuned.history] == ["pretrain", "finetune"]
    assert tuned.history[1]["clips"] == 2 and tuned.history[1]["config"]["learning_rate"] == 1e-4


@pytest.mark.parametrize("argv, problem", [
    (["generator", "sample", "missing.pt", "out.npz", "--count", "2"], "no such generator file"),
    (["generator", "sample", "missing.pt", "out.txt", "--count", "2"], "OUT must be a .npz file"),
    (["generator", "pretrain", "--out", "g.pt", "--steps", "0"], "--steps: must be >= 1"),
    (["generator", "pretrain", "--out", "g.pt", "--model.width", "30", "--model.heads", "4"], "multiple of heads"),
    (["generator", "finetune", "missing.pt", "x.npz", "--out", "g2.pt", "--finetune.learning-rate", "0"],
     "--finetune.learning-rate: must be > 0"),
])
def test_cli_bad_input_exits_2_with_one_line(tmp_path, monkeypatch, argv, problem):
    monkeypatch.chdir(tmp_path)
    code, out, err = _run(*argv)
    assert code == 2
    assert problem in err and len(err.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())
