"""``morph-warp eval`` end to end (in-process, so Warp's kernel cache is shared)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from morph_warp.assets import asset_path
from morph_warp.cli.main import main

SAMPLE = asset_path("samples/run_in_circle_results.npy")


def test_eval_bundled_sample_prints_table_and_json(tmp_path, capsys):
    out = tmp_path / "m.json"
    assert main(["eval", str(SAMPLE), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "float mm" in text and "mean" in text
    report = json.loads(out.read_text())
    assert len(report["clips"]) == 1
    clip = report["clips"][0]
    assert clip["frames"] == 196 and clip["fps"] == 20.0
    for key in ("penetrate_mm", "float_mm", "skate_mm", "pfc", "jitter", "bone_std_mm", "ik_residual_mm"):
        assert np.isfinite(clip[key])


def test_eval_dance_clips_float_and_ref_mpjpe(shared_data, tmp_path, capsys):
    files = sorted(str(p) for p in (shared_data / "mdm_dance").glob("*.npy"))
    out = tmp_path / "d.json"
    assert main(["eval", *files, "--ref", *files, "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert len(report["clips"]) == 10
    # the dance clips float about 12 cm above the floor (data README)
    assert report["mean"]["float_mm"] > 50.0
    assert report["mean"]["mpjpe_mm"] == 0.0
    assert "MPJPE mm" in capsys.readouterr().out


def test_eval_lifted_clip_floats_100mm_more(tmp_path):
    from morph_warp.motion.formats import read_motions, write_motions

    clip = read_motions(SAMPLE)[0]
    # the raw clip dips into the floor in places; lifted by 20 cm it is clear of it everywhere
    write_motions(tmp_path / "up.npz", [clip.translated([0, 0, 0.3])])
    write_motions(tmp_path / "base.npz", [clip.translated([0, 0, 0.2])])
    assert main(["eval", str(tmp_path / "base.npz"), str(tmp_path / "up.npz"), "--json", str(tmp_path / "r.json")]) == 0
    base, up = json.loads((tmp_path / "r.json").read_text())["clips"]
    assert base["penetrate_mm"] == 0.0
    assert up["float_mm"] - base["float_mm"] == pytest.approx(100.0, abs=0.01)


@pytest.mark.parametrize(
    "content, problem",
    [
        (np.zeros((0, 22, 3), np.float32), "frame"),
        (np.full((10, 22, 3), np.nan, np.float32), "NaN"),
        (np.zeros((10, 7, 3), np.float32), ""),
    ],
)
def test_eval_bad_input_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys, content, problem):
    bad = tmp_path / "bad.npy"
    np.save(bad, content)
    out = tmp_path / "never.json"
    assert main(["eval", str(bad), "--json", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "bad.npy" in err and problem in err
    assert not out.exists()


def test_eval_missing_file_and_unknown_format(tmp_path, capsys):
    assert main(["eval", str(tmp_path / "nope.npy")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["eval", str(SAMPLE), "--format", "fbx"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_console_script_exit_code(tmp_path):
    bad = tmp_path / "x.npy"
    bad.write_bytes(b"not a numpy file")
    proc = subprocess.run([sys.executable, "-m", "morph_warp", "eval", str(bad)], capture_output=True, text=True)
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1


def test_console_script_leaves_complete_outputs_after_skipping_teardown(tmp_path):
    """With Warp loaded, ``morph-warp`` exits through ``os._exit`` (cli.main.run): the table written to a pipe and
    the JSON report must be complete, and the exit code must be main's."""
    import json

    import os

    report = tmp_path / "r.json"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONUNBUFFERED", "MORPH_WARP_FULL_EXIT")}
    proc = subprocess.run([sys.executable, "-m", "morph_warp", "eval", str(SAMPLE), "--json", str(report)],
                          capture_output=True, text=True, env=env)  # buffered stdout: only the flush gets it out
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1].split()[0] == "mean"
    assert json.loads(report.read_text())
