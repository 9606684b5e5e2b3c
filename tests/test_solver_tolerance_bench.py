"""benchmarks/solver_tolerance.py on CPU: each arm's solver options reach the solver that refines and rolls out the
clips, the first arm is the drift baseline, and bad ``--options`` are refused."""

import argparse
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import solver_tolerance  # noqa: E402


def test_options_parse_only_json_objects():
    assert solver_tolerance.solver_options('{"tolerance": 1e-6}') == {"tolerance": 1e-6}
    for bad in ("tolerance=1e-6", "[1]", "3"):
        with pytest.raises(argparse.ArgumentTypeError):
            solver_tolerance.solver_options(bad)


def test_an_iteration_cap_reaches_the_solver_and_the_first_arm_is_the_baseline(tiny_checkpoint, monkeypatch):
    from morph_warp.assets import asset_path

    written = {}
    monkeypatch.setattr(solver_tolerance._report, "write_result", lambda name, payload: written.update({name: payload}) or name)
    code = solver_tolerance.main(["--checkpoint", str(tiny_checkpoint), "--motions", str(asset_path("samples/run_in_circle_results.npy")),
                                  "--options", "{}", '{"iterations": 1}', "--steps", "6", "--batch", "2", "--name", "t"])
    base, capped = written["t"]["arms"]
    assert code == 0 and capped["solver_options"]["iterations"] == 1 and "iterations" not in base["solver_options"]
    assert all(c["drift_mm"] == 0.0 for c in base["per_clip"].values())
    assert capped["load"]["steps"] == 6 and capped["load"]["solver_iterations_max_per_step"] <= 1.0
    assert base["load"]["solver_iterations_max_per_step"] > 1.0  # the default runs to convergence, past one iteration
    assert set(base["per_clip"]) == set(capped["per_clip"]) and base["overflow_world_steps"] >= 0
