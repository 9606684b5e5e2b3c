"""``benchmarks/refine_by_category.py``: imitation selection counted per procedural category."""

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import refine_by_category as R  # noqa: E402

MANIFEST = {"clips": [{"name": "a", "category": "run"}, {"name": "b", "category": "run"},
                      {"name": "c", "category": "walk"}, {"name": "d", "category": "walk"}]}


def _report(accepted: dict, errors: dict) -> dict:
    return {"clips": [{"name": n, "accepted": ok, "mpjpe_mm": errors[n]} for n, ok in accepted.items()]}


def test_counts_and_mean_error_of_accepted_clips_per_category():
    report = _report({"a": False, "b": True, "c": True, "d": True}, {"a": 900.0, "b": 70.0, "c": 40.0, "d": 60.0})
    table = R.by_category(report, R.categories(MANIFEST))
    assert table["run"] == {"clips": 2, "accepted": 1, "mpjpe_mm_accepted": 70.0}
    assert table["walk"] == {"clips": 2, "accepted": 2, "mpjpe_mm_accepted": 50.0}


def test_a_category_with_nothing_accepted_has_no_error():
    table = R.by_category(_report({"a": False}, {"a": 600.0}), R.categories(MANIFEST))
    assert table == {"run": {"clips": 1, "accepted": 0, "mpjpe_mm_accepted": None}}


def test_a_clip_missing_from_the_manifest_is_an_error():
    with pytest.raises(ValueError, match="'z'"):
        R.by_category(_report({"z": True}, {"z": 1.0}), R.categories(MANIFEST))


def test_main_prints_every_report_and_the_overall_row(tmp_path, capsys, monkeypatch):
    (tmp_path / "m.json").write_text(json.dumps(MANIFEST))
    (tmp_path / "one.json").write_text(json.dumps(_report({"a": False, "c": True}, {"a": 900.0, "c": 40.0})))
    (tmp_path / "two.json").write_text(json.dumps(_report({"a": True, "c": True}, {"a": 80.0, "c": 60.0})))
    written = {}
    monkeypatch.setattr(R._report, "write_result", lambda name, payload: written.update({name: payload}))
    assert R.main(["--manifest", str(tmp_path / "m.json"), "--report", f"one={tmp_path / 'one.json'}",
                   "--report", f"two={tmp_path / 'two.json'}", "--train-manifest", str(tmp_path / "m.json"),
                   "--name", "t"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["category", "in", "training", "one", "accepted", "one", "MPJPE", "mm", "two", "accepted",
                                "two", "MPJPE", "mm"]
    assert lines[-1].split() == ["all", "4", "1/2", "40.0", "2/2", "70.0"]
    assert written["t"]["by_category"]["two"]["run"]["accepted"] == 1


def test_a_category_only_a_later_report_has_gets_its_own_row(tmp_path, capsys, monkeypatch):
    (tmp_path / "m.json").write_text(json.dumps(MANIFEST))
    (tmp_path / "one.json").write_text(json.dumps(_report({"c": True}, {"c": 40.0})))
    (tmp_path / "two.json").write_text(json.dumps(_report({"a": True, "c": False}, {"a": 80.0, "c": 600.0})))
    monkeypatch.setattr(R._report, "write_result", lambda name, payload: None)
    R.main(["--manifest", str(tmp_path / "m.json"), "--report", f"one={tmp_path / 'one.json'}",
            "--report", f"two={tmp_path / 'two.json'}"])
    rows = {line.split()[0]: line.split()[1:] for line in capsys.readouterr().out.splitlines()[2:]}
    assert rows["walk"] == ["1/1", "40.0", "0/1", "-"]
    assert rows["run"] == ["0/0", "-", "1/1", "80.0"]


def test_a_training_evaluation_counts_clips_imitated_to_the_end():
    metrics = {"clips": 3, "last_eval": {"eval/per_clip": {"a": [1, 60.0, 1.0], "b": [0, 200.0, 0.4], "x": [1, 50.0, 1.0]}}}
    curve = {"final_eval_per_clip": metrics["last_eval"]["eval/per_clip"]}
    for doc in (metrics, curve):
        table = R.by_category(R.as_refine_report(doc), R.categories(MANIFEST), other="shared")
        assert table["run"] == {"clips": 2, "accepted": 1, "mpjpe_mm_accepted": 60.0}
        assert table["shared"] == {"clips": 1, "accepted": 1, "mpjpe_mm_accepted": 50.0}


def test_main_exits_2_on_a_clip_missing_from_the_manifest_without_other(tmp_path, capsys):
    (tmp_path / "m.json").write_text(json.dumps(MANIFEST))
    (tmp_path / "e.json").write_text(json.dumps({"final_eval_per_clip": {"z": [1, 50.0, 1.0]}}))
    assert R.main(["--manifest", str(tmp_path / "m.json"), "--report", f"e={tmp_path / 'e.json'}"]) == 2
    assert "'z'" in capsys.readouterr().err
