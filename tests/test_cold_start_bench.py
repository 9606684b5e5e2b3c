"""``benchmarks/cold_start.py``: the child refine with a given policy (``--checkpoint``) and the refusal of a missing one."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import cold_start as C  # noqa: E402


def test_the_child_refines_the_sample_with_the_given_policy(tiny_checkpoint):
    record = C.child("cpu", str(tiny_checkpoint))
    assert record["clips"] == 1 and 0 <= record["accepted"] <= 1
    assert record["refine_s"] >= record["simulate_s"] > 0 and record["in_process_s"] >= record["refine_s"]
    assert record["first_step_s"] is not None and record["first_step_s"] > 0


def test_a_missing_checkpoint_is_refused_before_any_process(tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        C.main(["--checkpoint", str(tmp_path / "none.pt"), "--name", "unused"])
    assert stop.value.code == 2 and "no such file" in capsys.readouterr().err
    assert not (Path(C.__file__).parent / "results" / "unused.json").exists()
