"""``benchmarks/contact_probe.py``: its contact argument, the policy copy it refines with (contact and floor), and that the copy's
contact reaches the simulation."""

import argparse
import dataclasses
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import contact_probe as P  # noqa: E402


def test_contact_argument_parses_and_rejects():
    assert P.parse_contact("0.0125:3") == (0.0125, 3)
    for bad in ("0.0125", "0:2", "-0.01:2", "x:2", "0.01:0", "0.01:1.5"):
        with pytest.raises(argparse.ArgumentTypeError):
            P.parse_contact(bad)


def test_the_set_flag_gives_a_name_and_its_paths_and_rejects_a_set_without_either(capsys):
    """``--set`` is the shared flag of contact_probe, survival and reference_limits (``_report.add_set_argument``)."""
    ap = argparse.ArgumentParser()
    P._report.add_set_argument(ap)
    args = ap.parse_args(["--set", "shared=a/mdm_dance,a/mdm_text", "--set", "walks=w,"])
    assert args.set == [("shared", ["a/mdm_dance", "a/mdm_text"]), ("walks", ["w"])]
    for bad in ("a/mdm_dance", "=a", "shared=", "shared=,"):
        with pytest.raises(SystemExit):
            ap.parse_args(["--set", bad])
        assert "expected NAME=PATH[,PATH...]" in capsys.readouterr().err


def test_frames_share_counts_the_frames_simulated_of_all_frames():
    sims = [SimpleNamespace(body_q=np.zeros((10, 24, 7)), reference_pos=np.zeros((10, 24, 3))),
            SimpleNamespace(body_q=np.zeros((5, 24, 7)), reference_pos=np.zeros((30, 24, 3)))]
    assert P.frames_share(SimpleNamespace(simulated=sims)) == pytest.approx(15 / 40)


def test_a_stiffer_contact_changes_the_refined_motion_and_leaves_the_policy_alone(tiny_checkpoint):
    from morph_warp.pipeline.policy import load_policy
    from morph_warp.pipeline.refine import read_inputs, refine_motions

    from _tiny import SAMPLE

    policy = load_policy(tiny_checkpoint)
    before = policy.env_config
    stiff = P.with_contact(policy, 0.0083, 4)
    assert stiff.env_config.contact_timeconst_s == 0.0083 and stiff.env_config.substeps == 4
    assert policy.env_config == before and stiff.actor_critic is policy.actor_critic
    motions = [read_inputs([Path(SAMPLE)], None, None)[0].frames(0, 40)]  # 2 s at 20 fps
    runs = [refine_motions(motions, p, device="cpu", batch=1) for p in (policy, stiff)]
    a, b = (r.simulated[0].body_q for r in runs)
    n = min(len(a), len(b))
    assert n > 1 and not np.allclose(a[:n], b[:n])


def test_a_floor_height_is_set_only_when_given(tiny_checkpoint):
    from morph_warp.pipeline.policy import load_policy

    policy = load_policy(tiny_checkpoint)
    before = policy.env_config
    raised = P.with_contact(policy, 0.0125, 3, 0.004)
    assert raised.env_config.floor_height_m == 0.004 and raised.env_config.substeps == 3
    kept = P.with_contact(policy, 0.0125, 3)
    assert kept.env_config.floor_height_m == policy.env_config.floor_height_m
    assert kept.env_config.floor_height_m != 0.004 and policy.env_config == before


def test_the_solimp_argument_parses_and_rejects():
    assert P.parse_solimp("policy") is None and P.parse_solimp("default") == ()
    assert P.parse_solimp("0.99,0.999,0.001") == (0.99, 0.999, 0.001)
    assert P.parse_solimp("0.9,0.95,0.001,0.5,2") == (0.9, 0.95, 0.001, 0.5, 2.0)
    for bad in ("0.9,0.95", "0.9,1.5,0.001", "x,0.9,0.001", "0.9,0.95,0"):
        with pytest.raises(argparse.ArgumentTypeError):
            P.parse_solimp(bad)


def test_a_solimp_is_set_only_when_given_and_reaches_the_solver(tiny_checkpoint):
    from morph_warp.pipeline.policy import load_policy
    from morph_warp.sim.env import build_env_worlds

    policy = load_policy(tiny_checkpoint)
    kept = P.with_contact(policy, 0.0083, 4)
    assert kept.env_config.contact_solimp == policy.env_config.contact_solimp == ()
    hard = P.with_contact(policy, 0.0083, 4, None, (0.95, 0.99, 0.001))
    assert hard.env_config.contact_solimp == (0.95, 0.99, 0.001) and policy.env_config.contact_solimp == ()
    worlds = build_env_worlds(dataclasses.replace(hard.env_config, world_count=1), device="cpu")
    np.testing.assert_allclose(worlds.solver.mjw_model.geom_solimp.numpy().reshape(-1, 5)[:, :3],
                               np.tile([0.95, 0.99, 0.001], (25, 1)), rtol=1e-6)


def test_a_toe_gain_scale_is_set_only_when_given(tiny_checkpoint):
    from morph_warp.pipeline.policy import load_policy

    policy = load_policy(tiny_checkpoint)
    assert P.with_contact(policy, 0.0083, 4).env_config.toe_gain_scale == policy.env_config.toe_gain_scale == 1.0
    soft = P.with_contact(policy, 0.0083, 4, None, None, 0.4)
    assert soft.env_config.toe_gain_scale == 0.4 and policy.env_config.toe_gain_scale == 1.0
