"""The evaluation-env benchmark (``benchmarks/eval_reuse.py``) on CPU: a new env per call against one kept env give
the same results bit for bit, and the record says so."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import eval_reuse  # noqa: E402


def test_kept_and_new_envs_agree_and_the_record_has_every_call(tiny_checkpoint, monkeypatch, capsys):
    from morph_warp.assets import asset_path

    written = {}
    monkeypatch.setattr(eval_reuse._report, "write_result", lambda name, payload: written.update({name: payload}) or name)
    code = eval_reuse.main(["--checkpoint", str(tiny_checkpoint), "--motions", str(asset_path("samples/run_in_circle_results.npy")),
                            "--repeats", "2", "--batch", "2", "--name", "t"])
    record = written["t"]
    assert code == 0 and record["identical_results"] is True
    assert len(record["new_env_s"]) == len(record["kept_env_s"]) == 2 and record["worlds"] <= 2
    assert record["new_env_completed_spread"] == record["kept_env_mpjpe_mm_spread"] == 0.0
    assert "identical results: True" in capsys.readouterr().out
