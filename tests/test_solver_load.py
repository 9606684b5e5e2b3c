"""The benchmarks' physics-workload sampler (``benchmarks/_solver_load.py``) and the env benchmark's standing
reference, on the CPU: the samples are the solver's own per-world numbers, and the standing humanoid is in contact."""

import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import env_throughput  # noqa: E402
from _solver_load import SolverLoad  # noqa: E402


def test_standing_env_samples_match_the_solver_and_stand_on_the_feet():
    from morph_warp.sim.env import EnvConfig, ImitationEnv

    reference = env_throughput.standing_reference(30.0, seconds=1.0)
    env = ImitationEnv(reference, EnvConfig(world_count=2, seed=0), device="cpu")
    env.reset()
    load = SolverLoad(env.worlds.solver, steps=2)
    data = env.worlds.solver.mjw_data
    rows, iterations = [], []
    for _ in range(3):  # one more step than the sampler keeps
        env.step(torch.zeros(2, env.action_size))
        load.sample()
        rows.append(data.nefc.numpy().copy())
        iterations.append(data.solver_niter.numpy().copy())
    rows, iterations = np.array(rows[:2], np.float64), np.array(iterations[:2], np.float64)
    out = load.summary()
    assert out["samples"] == 2
    assert out["constraint_rows_mean"] == rows.mean()
    assert out["constraint_rows_max_per_step"] == rows.max(axis=1).mean()
    assert out["solver_iterations_mean"] == iterations.mean()
    assert out["solver_iterations_max_per_step"] == iterations.max(axis=1).mean()
    assert out["constraint_rows_mean"] > 30  # both box feet flat on the floor
    assert env.done.sum() == 0  # standing in the rest pose, nothing fails
    assert SolverLoad(env.worlds.solver, steps=1).summary() == {}
