"""Where the GPU time of a training env step goes: Warp's per-kernel timings, summed by the module that defines
each kernel (MuJoCo Warp's collision, smooth dynamics, constraint, solver...; ours), beside the step's real speed.

    python benchmarks/step_profile.py --motions data/mdm_dance data/mdm_text RUNS/proc/clips \\
        --checkpoint OUT/best_policy.pt --worlds 16384 --options '{}' '{"njmax": 128}'

For each ``--options`` arm (``SolverMuJoCo`` keyword arguments over the checkpoint's env, as
``solver_tolerance.py`` takes them), under each ``--mass-factor``, the training env of the checkpoint
(``auto_reset``, ``--worlds`` worlds, the clips) steps under the policy's sampled actions: first ``--steps`` steps replayed from the CUDA graph, timed as
training runs them (ms a step); then ``--profile-steps`` more launched kernel by kernel (``ImitationEnv.step``
with ``capture=False``) inside ``warp.timing_begin`` / ``timing_end``, which times every kernel, copy and
memset on the GPU. Kernel launches outside a graph cost more host time than in one, and MuJoCo Warp's solver loop
then checks on the host whether to go on, so the profiled steps take longer than the timed ones; the shares of GPU
time by module are what they are for. Warp times no CPU kernels: on CPU the script runs end to end (a smoke test)
with an empty module table. Writes ``benchmarks/results/<--name>.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import re
import sys
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import environment, format_table, write_result  # noqa: E402
from _solver_load import SolverLoad  # noqa: E402
from solver_tolerance import solver_options, with_solver_options  # noqa: E402

_PREFIX = re.compile(r"^(forward|backward) kernel ")
_SUFFIX = re.compile(r"(_cuda_kernel_(forward|backward))?(_[0-9a-f]{8})?$")


def kernel_key(name: str) -> str:
    """The kernel key in a Warp timing name: without a "forward kernel " prefix, a "_cuda_kernel_forward" suffix
    and the 8-digit hash (``timing_end`` names a kernel of a ``module="unique"`` Warp module, as MuJoCo Warp's
    kernel factories make, without the prefix)."""
    return _SUFFIX.sub("", _PREFIX.sub("", name), count=1)


def kernel_modules() -> dict[str, str]:
    """Kernel key -> the Python module that defines the kernel's function (for a factory's kernel, the factory's
    module, e.g. ``mujoco_warp._src.smooth``; else the Warp module's name), over every Warp module loaded so far (a
    key two modules define maps to the first)."""
    import warp._src.context as context

    out: dict[str, str] = {}
    for module_name, module in list(context.user_modules.items()):
        for key, kernel in list(module.kernels.items()):
            out.setdefault(key, getattr(getattr(kernel, "func", None), "__module__", None) or module_name)
    return out


def group_timings(results, modules: dict[str, str], steps: int) -> dict:
    """Sum Warp ``TimingResult`` s (``name``, ``elapsed`` ms) over ``steps`` env steps.

    Kernels are named as :func:`kernel_key` reads them; copies and memsets under their own names. Returns
    ``{"by_module": {module: ms a step}, "by_kernel": {KEY: ms a step}, "launches": {KEY: launches a step},
    "total_ms": ms a step}``, each dict sorted by time, largest first. Kernels of no known module go under
    "(other kernels)", Warp's built-in kernels under "(warp builtins)", copies and memsets under
    "(copies and memsets)"."""
    by_module: dict[str, float] = defaultdict(float)
    by_kernel: dict[str, float] = defaultdict(float)
    launches: dict[str, int] = defaultdict(int)
    for r in results:
        name = r.name
        if name.startswith(("memcpy", "memset")):
            key = module = "(copies and memsets)"
        elif name.startswith("builtin kernel "):
            key, module = name, "(warp builtins)"
        else:
            key = kernel_key(name)
            module = modules.get(key, "(other kernels)")
        by_module[module] += r.elapsed
        by_kernel[key] += r.elapsed
        launches[key] += 1
    n = max(1, int(steps))

    def per_step(d):
        return {k: v / n for k, v in sorted(d.items(), key=lambda kv: -kv[1])}

    return {"by_module": per_step(by_module), "by_kernel": per_step(by_kernel),
            "launches": {k: launches[k] / n for k in per_step(by_kernel)}, "total_ms": sum(by_module.values()) / n}


def profile_arm(args, policy, reference, options: dict, dense: bool, block_dim: int | None = None) -> dict:
    """One arm: the timed graph steps, then the profiled ones (see the module docstring); ``dense``: the env's
    ``dense_mass_factor``; ``block_dim``: threads a world's dense tile Cholesky launches with (MuJoCo Warp's
    ``BlockDim.cholesky_factorize`` and ``cholesky_factorize_solve``, set on the built solver before the graph is
    captured; None: the build's, ``sim.humanoid.DENSE_FACTOR_BLOCK_DIM``)."""
    import torch
    import warp as wp

    from morph_warp.sim.env import ImitationEnv
    from morph_warp.sim.humanoid import set_dense_factor_threads

    cfg = dataclasses.replace(with_solver_options(policy, options).env_config, world_count=args.worlds, seed=0,
                              auto_reset=True, dense_mass_factor=dense)
    env = ImitationEnv(reference, cfg, device=args.device)
    if block_dim is not None:
        set_dense_factor_threads(env.worlds.solver, block_dim)
    torch.manual_seed(0)
    obs = env.reset()

    @torch.no_grad()
    def act(o):  # sampled, as training's collection acts
        x = o if policy.normalizer is None else policy.normalizer(o)
        return policy.actor_critic.act(x)[0]

    for _ in range(args.warmup):  # graph capture, and the humanoids off their start states
        obs, _, _ = env.step(act(obs))
    device = env.obs.device

    def sync():
        if device.type == "cuda":
            torch.cuda.synchronize(device)

    load = SolverLoad(env.worlds.solver, args.steps)
    sync()
    t = time.perf_counter()
    for _ in range(args.steps):
        obs, _, _ = env.step(act(obs))
        load.sample()
    sync()
    graph_ms = (time.perf_counter() - t) / args.steps * 1e3
    wp.timing_begin(cuda_filter=wp.TIMING_ALL)
    t = time.perf_counter()
    for _ in range(args.profile_steps):
        obs, _, _ = env.step(act(obs), capture=False)
    sync()
    uncaptured_ms = (time.perf_counter() - t) / args.profile_steps * 1e3
    results = wp.timing_end()
    out = {"options": options, "dense_mass_factor": dense, "cholesky_block_dim": block_dim, "graph_ms_per_step": graph_ms, "uncaptured_ms_per_step": uncaptured_ms,
           "world_steps_per_s": args.worlds / graph_ms * 1e3, "solver_load": load.summary(),
           **group_timings(results, kernel_modules(), args.profile_steps)}
    del env
    gc.collect()
    return out


def arm_label(arm: dict) -> str:
    """An arm's solver options and mass factorisation, as table text."""
    factor = "sparse"
    if arm["dense_mass_factor"]:
        factor = "dense" if arm.get("cholesky_block_dim") is None else f"dense/{arm['cholesky_block_dim']}"
    return f"{arm['options'] or '{}'} {factor}"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--motions", nargs="+", required=True, help="motion files or folders (the training clips)")
    p.add_argument("--checkpoint", default=None,
                   help="policy whose env settings and sampled actions are stepped (default: the bundled policy)")
    p.add_argument("--device", default="cuda", help="simulation and policy device (default cuda; see above for CPU)")
    p.add_argument("--worlds", type=int, default=16384, help="parallel worlds (default 16384)")
    p.add_argument("--warmup", type=int, default=10, help="untimed policy steps first (default 10)")
    p.add_argument("--steps", type=int, default=32, help="timed policy steps replayed from the graph (default 32)")
    p.add_argument("--profile-steps", type=int, default=4, help="policy steps launched kernel by kernel and "
                   "profiled (default 4)")
    p.add_argument("--options", nargs="+", type=solver_options, default=[{}],
                   help="SolverMuJoCo keyword arguments as JSON objects, one per arm (default: '{}', the policy's own)")
    p.add_argument("--mass-factor", choices=("dense", "sparse", "both"), default="dense",
                   help="the humanoid's mass matrix factorised densely (EnvConfig.dense_mass_factor, the default), by "
                        "MuJoCo Warp's sparse LDL, or both: every --options arm under each (default dense)")
    p.add_argument("--block-dims", nargs="+", type=int, default=[None], metavar="N",
                   help="for the dense arms: threads a world's tile Cholesky launches with, one arm each "
                        "(default: the build's, sim.humanoid.DENSE_FACTOR_BLOCK_DIM)")
    p.add_argument("--top", type=int, default=15, help="kernels listed per arm (default 15)")
    p.add_argument("--name", default="step_profile", help="results file benchmarks/results/NAME.json")
    args = p.parse_args(argv)
    if not str(args.device).startswith("cuda"):
        print("note: Warp times CUDA activity only, so on this device the by-module table stays empty "
              "(a smoke run of the script)")

    import torch
    import warp as wp

    from morph_warp.cli.common import expand_inputs
    from morph_warp.pipeline.policy import bundled_checkpoint, load_policy
    from morph_warp.pipeline.train import load_motions
    from morph_warp.sim.reference import build_reference

    wp.config.enable_backward = False
    torch.backends.cuda.matmul.allow_tf32 = True  # as training sets it
    checkpoint = args.checkpoint or bundled_checkpoint()
    policy = load_policy(checkpoint, device=args.device)
    clips = load_motions(expand_inputs(args.motions), max_tilt_deg=policy.max_tilt_deg)  # as training prepares them
    reference = build_reference(clips, float(policy.env_config.control_hz))
    factors = {"dense": (True,), "sparse": (False,), "both": (False, True)}[args.mass_factor]
    arms = [profile_arm(args, policy, reference, options, dense, block_dim) for options in args.options
            for dense in factors for block_dim in (args.block_dims if dense else [None])]

    modules = list(dict.fromkeys(m for arm in arms for m in arm["by_module"]))
    header = ["GPU ms a step by module"] + [arm_label(arm) for arm in arms]
    rows = [[m] + [arm["by_module"].get(m, 0.0) for arm in arms] for m in modules]
    rows += [["all GPU activity (profiled steps)"] + [arm["total_ms"] for arm in arms],
             ["ms a step, launched one by one"] + [arm["uncaptured_ms_per_step"] for arm in arms],
             ["ms a step, CUDA graph (as training)"] + [arm["graph_ms_per_step"] for arm in arms],
             ["solver its, slowest world"] + [arm["solver_load"].get("solver_iterations_max_per_step", "-") for arm in arms]]
    print(format_table(header, rows))
    for arm in arms:
        top = list(arm["by_kernel"].items())[: args.top]
        print(f"\nlargest kernels, {arm_label(arm)}:")
        print(format_table(["kernel", "ms a step", "launches a step"],
                           [[k, v, arm["launches"][k]] for k, v in top]))
    payload = {"benchmark": "step_profile", **environment(args.device), "checkpoint": Path(checkpoint).name,
               "worlds": args.worlds, "clips": int(reference.clip_count), "steps": args.steps,
               "profile_steps": args.profile_steps, "arms": arms}
    print("wrote", write_result(args.name, payload))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
