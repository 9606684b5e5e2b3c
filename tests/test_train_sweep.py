"""The sweep benchmark's choice of the best run (``benchmarks/train_sweep.py``): at the common iteration or at each
run's end, where a run's final evaluation (metrics.json) stands in for its last periodic one."""

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import train_sweep  # noqa: E402


def _rows(evals: dict, last: int) -> list[dict]:
    """History rows 1..last with evaluations {iteration: completed share}."""
    rows = []
    for i in range(1, last + 1):
        row = {"iteration": i, "success_rate": 0.1, "episode_length": 20.0, "mpjpe_mm": 200.0, "reward/total": 0.3,
               "approx_kl": 0.01, "learning_rate": 1e-5}
        if i in evals:
            row.update({"eval/completed": evals[i], "eval/mpjpe_mm": 150.0})
        rows.append(row)
    return rows


def test_end_comparison_uses_each_runs_final_evaluation(tmp_path):
    # "short" iterations: 40 of them, evaluated at 20 and 40; "long": 10, evaluated at 10, and finally at 12
    short = _rows({20: 0.1, 40: 0.3}, 40)
    long_rows = _rows({10: 0.2}, 12)
    (tmp_path / "metrics.json").write_text(json.dumps(
        {"last_eval": {"eval/completed": 0.5, "eval/mpjpe_mm": 120.0}, "last_eval_iteration": 12}))
    summary = {
        "short": {"at_common": train_sweep.window_means(short, 12), "at_end": train_sweep.window_means(short, 40)},
        "long": {"at_common": train_sweep.window_means(long_rows, 12),
                 "at_end": train_sweep.with_final_eval(train_sweep.window_means(long_rows, 12), tmp_path / "metrics.json")},
    }
    assert summary["long"]["at_end"]["eval/completed"] == 0.5 and summary["long"]["at_end"]["eval_iteration"] == 12
    assert summary["short"]["at_common"]["eval/completed"] is None  # no evaluation up to iteration 12
    assert train_sweep.pick_best(summary, "common") == "long"
    assert train_sweep.pick_best(summary, "end") == "long"
    summary["short"]["at_end"]["eval/completed"] = 0.6
    assert train_sweep.pick_best(summary, "common") == "long" and train_sweep.pick_best(summary, "end") == "short"


def test_a_final_evaluation_older_than_the_history_is_ignored(tmp_path):
    rows = _rows({10: 0.2}, 10)
    (tmp_path / "metrics.json").write_text(json.dumps(
        {"last_eval": {"eval/completed": 0.9, "eval/mpjpe_mm": 1.0}, "last_eval_iteration": 8}))
    window = train_sweep.window_means(rows, 10)
    assert train_sweep.with_final_eval(window, tmp_path / "metrics.json") == window
    assert train_sweep.with_final_eval(window, tmp_path / "missing.json") == window


def test_with_equal_completions_the_run_that_survives_longer_wins_over_a_lower_mpjpe():
    # a policy that falls at once has a low MPJPE over its few frames: survival ranks before MPJPE
    def window(survived, mpjpe):
        return {"eval/completed": 0.0, "eval/survived": survived, "eval/mpjpe_mm": mpjpe, "success_rate": 0.1,
                "episode_length": 20.0}
    summary = {"falls_early": {"at_end": window(0.05, 90.0)}, "walks_on": {"at_end": window(0.40, 160.0)}}
    assert train_sweep.pick_best(summary, "end") == "walks_on"
    summary["falls_early"]["at_end"]["eval/completed"] = 0.1
    assert train_sweep.pick_best(summary, "end") == "falls_early"
    # histories written before eval/survived existed still compare (on completion, then MPJPE)
    rows = _rows({10: 0.2}, 10)
    assert train_sweep.window_means(rows, 10)["eval/survived"] is None


def test_report_only_compares_runs_already_on_disk_without_training(tmp_path, monkeypatch, capsys):
    import functools
    results = tmp_path / "results"
    monkeypatch.setattr(train_sweep._report, "write_result",
                        functools.partial(train_sweep._report.write_result, directory=results))
    for name, survived in (("slow", 0.2), ("fast", 0.5)):
        rows = _rows({10: 0.0}, 10)
        rows[-1]["eval/survived"] = survived
        for r in rows:
            r["env_steps"] = 2048 * r["iteration"]
        (tmp_path / name).mkdir()
        (tmp_path / name / "history.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    argv = ["--out", str(tmp_path), "--motions", "WALKS/clips", "--device", "cpu", "--report-only", "--name", "t",
            "--config", "slow=--ppo.desired-kl 0.03", "--config", "fast=--ppo.desired-kl 0.1"]
    assert train_sweep.main(argv) == 0
    assert (tmp_path / "best.txt").read_text() == "fast\n"
    saved = json.loads((results / "t.json").read_text())
    assert saved["report_only"] and saved["runs"]["fast"]["flags"] == "--ppo.desired-kl 0.1"
    assert saved["runs"]["slow"]["exit_code"] is None and not (tmp_path / "slow" / "log.txt").exists()
    with pytest.raises(SystemExit):  # a config without a run on disk is an error, not a silent row
        train_sweep.main(argv + ["--config", "missing="])
    assert "no history.jsonl for missing" in capsys.readouterr().err


def test_a_resumed_run_drops_the_flags_that_only_start_it():
    flags = ["--ppo.desired-kl", "0.1", "--init", "default", "--init-critic-iterations", "20", "--eval-every", "25"]
    assert train_sweep.resume_flags(flags) == ["--ppo.desired-kl", "0.1", "--eval-every", "25"]
    assert train_sweep.resume_flags(["--init=RUN/policy.pt", "--env.k-vel", "3"]) == ["--env.k-vel", "3"]
    assert train_sweep.resume_flags(["--env.w-slip", "0.5"]) == ["--env.w-slip", "0.5"]
