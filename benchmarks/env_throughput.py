"""Policy steps per second of the imitation environment vs raw Newton stepping of the same humanoid.

    python benchmarks/env_throughput.py --device cuda --worlds 1024 4096 8192 16384

For each world count, in the same process and on the same card:
- raw: ``build_humanoid_worlds`` + SolverMuJoCo, the same solver steps per policy step (60 Hz x 2
  substeps, 30 Hz policy = 4 solver steps of 1/120 s), captured in a CUDA graph, no env work;
- env: ``ImitationEnv.step`` with random actions (actions -> targets, the same physics, frame advance,
  reward/termination kernels, hard-negative weights, resets, observations), one CUDA graph.
- env standing: the same env imitating the humanoid standing in its rest pose, with zero actions: the raw
  benchmark's physics workload (standing on the box feet), so its overhead over raw is the env's own work.
Reports policy steps/s (worlds x steps / s), the env/raw ratio, the GPU memory Warp holds after the run, and the
physics workload of each (mean constraint rows per world and solver iterations, ``_solver_load``): the raw humanoid
stands on its box feet (about 64 rows; CPU), the env's random-action humanoids on the sample clip are mostly out of
contact (about 4), so that ratio compares unlike workloads; the standing one compares like with like.
With ``--feedforward`` the env also runs with ``velocity_feedforward`` (two actuators per hinge), side by side,
and its steps/s are reported against the plain env's.
Writes ``benchmarks/results/<--name>.json`` (default ``env_throughput``). Target: env work adds <= 25% over raw at 8k worlds.
"""

from __future__ import annotations

import argparse
import gc
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import environment, format_table, write_result  # noqa: E402
from _solver_load import SolverLoad  # noqa: E402


def _time(fn, steps: int, sync) -> float:
    fn()
    sync()
    t0 = time.perf_counter()
    for _ in range(steps):
        fn()
    sync()
    return time.perf_counter() - t0


def bench_raw(world_count: int, device: str, steps: int, solver_steps: int, dt: float) -> dict:
    import warp as wp

    from morph_warp.sim.humanoid import build_humanoid_worlds

    w = build_humanoid_worlds(world_count, device=device, gains="phc")
    load = SolverLoad(w.solver, steps + 1)  # _time's warm-up call samples too

    def simulate():
        for _ in range(solver_steps):
            w.state_0.clear_forces()
            w.solver.step(w.state_0, w.state_1, w.control, None, dt)
            w.state_0, w.state_1 = w.state_1, w.state_0

    dev = wp.get_device(device)
    if dev.is_cuda:
        simulate()  # warm-up outside the capture (module loads)
        with wp.ScopedCapture(device=dev) as cap:
            simulate()
        graph = cap.graph

        def run():
            wp.capture_launch(graph)
    else:
        run = simulate
    seconds = _time(lambda: (run(), load.sample()), steps, lambda: wp.synchronize_device(dev))
    mem = _used_memory(dev)
    finite = bool(np.isfinite(w.state_0.body_q.numpy()).all())
    del w
    return {"steps_per_s": world_count * steps / seconds, "memory_gib": mem, "finite": finite, "solver_load": load.summary()}


def bench_env(world_count: int, device: str, steps: int, reference, random_actions: bool = True, **config) -> dict:
    import torch
    import warp as wp

    from morph_warp.sim.env import EnvConfig, ImitationEnv

    env = ImitationEnv(reference, EnvConfig(world_count=world_count, seed=0, **config), device=device)
    env.reset()
    gen = torch.Generator(device=env.actions.device).manual_seed(0)
    actions = torch.empty_like(env.actions)

    load = SolverLoad(env.worlds.solver, steps + 1)

    if not random_actions:
        actions.zero_()

    def run():
        if random_actions:
            actions.uniform_(-1.0, 1.0, generator=gen)
        env.step(actions)
        load.sample()

    dev = wp.get_device(device)
    seconds = _time(run, steps, lambda: wp.synchronize_device(dev))
    mem = _used_memory(dev)
    finite = bool(torch.isfinite(env.obs).all() and torch.isfinite(env.reward).all())
    done_rate = float(env.done.float().mean())
    del env
    return {"steps_per_s": world_count * steps / seconds, "memory_gib": mem, "finite": finite, "done_rate_last": done_rate,
            "solver_load": load.summary()}


HEADER = ["worlds", "raw steps/s", "env steps/s", "env overhead", "env standing steps/s", "standing overhead",
          "raw GiB", "env GiB", "raw rows / its", "env rows / its", "standing rows / its"]


def rows_and_iterations(result: dict) -> str:
    """Mean constraint rows per world and solver iterations of a run (its physics workload)."""
    load = result.get("solver_load") or {}
    return f"{load['constraint_rows_mean']:.1f} / {load['solver_iterations_mean']:.2f}" if load else "-"


def standing_reference(fps: float, seconds: float = 10.0):
    """A reference of the humanoid standing in its rest pose on the floor (``seconds`` long): with zero actions the
    env's humanoids stand on their feet, the raw benchmark's physics workload."""
    from morph_warp.motion import quat
    from morph_warp.motion.body_shapes import smpl_body_shapes
    from morph_warp.motion.kinematics import forward_kinematics
    from morph_warp.motion.motion import Motion
    from morph_warp.sim.humanoid import load_humanoid_spec
    from morph_warp.sim.humanoid_asset import standing_root_position
    from morph_warp.sim.reference import build_reference

    frames = int(round(seconds * fps))
    root = np.tile(standing_root_position(smpl_body_shapes(), load_humanoid_spec().skeleton()), (frames, 1))
    rotations = quat.identity((frames, 24))
    joints = forward_kinematics(rotations, root)[1]
    return build_reference([Motion(joints=joints, fps=fps, rotations=rotations, root_translation=root, name="stand")], fps)


def _used_memory(dev) -> float | None:
    """GiB currently allocated by Warp on the device (model, solver, env buffers); None on CPU."""
    import warp as wp

    if not dev.is_cuda:
        return None
    return wp.get_mempool_used_mem_current(dev) / 2**30


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cuda")
    p.add_argument("--worlds", type=int, nargs="+", default=[1024, 4096, 8192, 16384])
    p.add_argument("--steps", type=int, default=200, help="timed policy steps per size")
    p.add_argument("--name", default="env_throughput", help="results file benchmarks/results/NAME.json (default env_throughput)")
    p.add_argument("--feedforward", action="store_true",
                   help="also time the env with EnvConfig.velocity_feedforward (random actions), side by side")
    args = p.parse_args()

    import warp as wp

    wp.config.enable_backward = False
    wp.config.log_level = wp.LOG_WARNING
    from morph_warp.assets import asset_path
    from morph_warp.motion.formats import read_motions
    from morph_warp.sim.env import EnvConfig
    from morph_warp.sim.reference import build_reference

    cfg = EnvConfig()
    clips = read_motions(asset_path("samples/run_in_circle_results.npy"))
    reference = build_reference(clips, cfg.control_hz)
    standing = standing_reference(cfg.control_hz)
    rows, results = [], []
    for n in args.worlds:
        raw = bench_raw(n, args.device, args.steps, cfg.solver_steps_per_control, 1.0 / (cfg.physics_hz * cfg.substeps))
        gc.collect()
        env = bench_env(n, args.device, args.steps, reference)
        gc.collect()
        stand = bench_env(n, args.device, args.steps, standing, random_actions=False)
        gc.collect()
        if args.feedforward:
            ff = bench_env(n, args.device, args.steps, reference, velocity_feedforward=True)
            gc.collect()
            env["feedforward"] = ff
            print(f"{n} worlds: env with velocity feedforward {ff['steps_per_s']:.0f} steps/s, "
                  f"{ff['steps_per_s'] / env['steps_per_s']:.3f} x the plain env", flush=True)
        ratio = raw["steps_per_s"] / env["steps_per_s"]
        stand_ratio = raw["steps_per_s"] / stand["steps_per_s"]
        results.append({"worlds": n, "raw": raw, "env": env, "env_overhead": ratio - 1.0,
                        "env_standing": stand, "env_standing_overhead": stand_ratio - 1.0})
        rows.append([n, raw["steps_per_s"], env["steps_per_s"], f"{100 * (ratio - 1):.1f}%",
                     stand["steps_per_s"], f"{100 * (stand_ratio - 1):.1f}%",
                     raw["memory_gib"] if raw["memory_gib"] is not None else "-", env["memory_gib"] if env["memory_gib"] is not None else "-",
                     rows_and_iterations(raw), rows_and_iterations(env), rows_and_iterations(stand)])
        print(format_table(HEADER, rows[-1:]), flush=True)
    print()
    print(format_table(HEADER, rows))
    print("target: env overhead <= 25% at 8192 worlds")
    payload = {"benchmark": "env_throughput", **environment(args.device), "policy_hz": cfg.control_hz,
               "solver_steps_per_policy_step": cfg.solver_steps_per_control, "timed_steps": args.steps, "results": results}
    print("wrote", write_result(args.name, payload))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
