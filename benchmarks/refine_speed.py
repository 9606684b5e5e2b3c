"""Speed of `morph-warp refine` on a large batch (issue 6 target: >= 2,000x real time for 1,000 ten-second
clips on one H100).

    python benchmarks/refine_speed.py --checkpoint assets/default_policy.pt --device cuda --count 1000 --batch 1000

Generates ``--count`` procedural clips of ``--seconds`` (``--artifacts random``, the code path of
`morph-warp generate`) into a temporary directory, reads them back, refines a few first in an env of the timed
call's world count (kernel compiles and module loads are not timed; the timed call's env still captures its own
graph in its first step, which the simulate stage's parts show), then refines all of them in one call of
``pipeline.retry.refine_with_retries`` (``pipeline.refine.refine_motions``, then ``--retries`` more tries of the
rejected clips, as ``morph-warp refine``) with ``--batch`` parallel worlds and times its stages: prepare
(preprocessing and reference arrays in the worker processes, CPU; on CUDA the humanoid worlds are built meanwhile),
env build, simulate (physics + policy; the input metrics run in the workers meanwhile), metrics (resampling, MPJPE,
selection, output metrics, CPU); with sequential tries each pass's own seconds too. Real-time factor = seconds of motion / wall seconds, for the
simulation alone and for the whole call. Writes ``benchmarks/results/<--name>.json``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import _refine_env  # noqa: E402
from _mass_factor_choice import add_mass_factor_flag, chosen_mass_factor  # noqa: E402
import _report  # noqa: E402
import _solver_load  # noqa: E402

TARGET_FACTOR = 2000.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", required=True, help="policy checkpoint (training checkpoint or exported policy)")
    ap.add_argument("--device", default="cuda", help="simulation and policy device (default cuda)")
    ap.add_argument("--count", type=int, default=1000, help="clips (default 1000)")
    ap.add_argument("--seconds", type=float, default=10.0, help="seconds per clip (default 10)")
    ap.add_argument("--batch", type=int, default=1000, help="parallel worlds (default 1000)")
    ap.add_argument("--workers", type=int, default=8, help="processes generating the clips (default 8)")
    ap.add_argument("--refine-workers", type=int, default=None,
                    help="processes for refine's per-clip host stages (default: refine's own, min(CPUs, 8))")
    ap.add_argument("--chunk-seconds", type=float, default=20.0,
                    help="refine's --chunk-seconds (default 20: 10 s clips run whole). Shorter chunks put more worlds in "
                         "parallel (give --batch >= the chunk count) and take fewer sequential steps. On an H100, 3 s chunks in 5,000 worlds "
                         "simulated no faster than whole clips in 1,000 (RESULTS.md)")
    ap.add_argument("--chunk-overlap-seconds", type=float, default=2.0, help="refine's --chunk-overlap-seconds (default 2)")
    ap.add_argument("--prebuild-worlds", choices=("default", "off", "on", "both"), default="default",
                    help="refine_motions(prebuild_worlds=): build the env's humanoid worlds while the worker "
                         "processes start and prepare the clips; 'both' times a call without, then one with, and prints them side by side "
                         "(the table and the file's other fields are the second call's; default: refine's, on with CUDA)")
    ap.add_argument("--retries", type=int, default=None,
                    help="refine's --retries: more tries of the rejected clips, moved along the floor, inside the timed "
                         "call (default: refine's default, pipeline.retry.DEFAULT_RETRIES)")
    ap.add_argument("--retry-mode", choices=("sequential", "parallel", "both"), default=None,
                    help="refine's --retry-mode; 'both' times a call with sequential tries, then one with parallel "
                         "tries, and prints them side by side (the table and the file's other fields are the second "
                         "call's; default: refine's default, pipeline.retry.DEFAULT_RETRY_MODE)")
    add_mass_factor_flag(ap)
    ap.add_argument("--name", default="refine_speed", help="results file benchmarks/results/NAME.json")
    ap.add_argument("--decompose", action=argparse.BooleanOptionalAction, default=True,
                    help="after the timed call, step an env of the same world count for the same number of steps four "
                         "ways (env.step alone; with the policy; with the policy and the trajectory copy, as refine "
                         "does; env.step alone with failed worlds restarting, as in training) to show where the "
                         "simulation time goes (default on)")
    args = ap.parse_args(argv)
    from morph_warp.motion.procedural.compose import MIN_SECONDS

    if not args.seconds >= MIN_SECONDS:
        ap.error(f"--seconds must be >= {MIN_SECONDS} (the shortest procedural clip)")
    if args.retry_mode == "both" and args.prebuild_worlds == "both":
        ap.error("--retry-mode both and --prebuild-worlds both cannot be combined (one side by side a run)")

    from morph_warp.motion.procedural.dataset import SetConfig, generate_set
    from morph_warp.pipeline.policy import load_policy
    from morph_warp.pipeline.refine import DEFAULT_TAU_M, read_inputs, refine_motions
    from morph_warp.pipeline.retry import DEFAULT_RETRIES, DEFAULT_RETRY_MODE, placements, refine_with_retries, retry_summary

    retries = DEFAULT_RETRIES if args.retries is None else args.retries
    mode = DEFAULT_RETRY_MODE if args.retry_mode is None else args.retry_mode
    modes = ("sequential", "parallel") if mode == "both" else (mode,)
    policy = chosen_mass_factor(load_policy(args.checkpoint, device=args.device), args.mass_factor)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        generate_set(SetConfig(out=Path(tmp), count=args.count, seconds=args.seconds, artifacts="random"),
                     workers=args.workers)
        gen_s = time.perf_counter() - t0
        motions = read_inputs(sorted((Path(tmp) / "clips").glob("*.npz")))
    motion_s = sum(m.duration for m in motions)
    # warm-up on 8 clips in an env of the timed call's world count, so that kernel loads and any compile that a world
    # count could still bring (sim.humanoid.SHARED_COLLISION_FIELDS: before them, one per new count) are not timed
    chunked = args.chunk_seconds < args.seconds
    for per_clip in sorted({placements(retries, each, DEFAULT_TAU_M) for each in modes}):
        warm_worlds = args.batch if chunked else min(args.batch, per_clip * len(motions))
        refine_motions(motions[:8], policy, device=args.device, batch=8, world_count=warm_worlds)
    calls = {}
    labels = {None: "refine's default (prebuilt on CUDA)", False: "worlds built in the env", True: "prebuilt during prepare"}
    keys_by_setting = {None: "default", False: "off", True: "on"}
    for prebuild in {"default": (None,), "off": (False,), "on": (True,), "both": (False, True)}[args.prebuild_worlds]:
        for each in modes:
            t0 = time.perf_counter()
            result = refine_with_retries(motions, policy, retries=retries, device=args.device, batch=args.batch,
                                         workers=args.refine_workers, chunk_s=args.chunk_seconds,
                                         chunk_overlap_s=args.chunk_overlap_seconds, prebuild_worlds=prebuild, mode=each)
            wall = time.perf_counter() - t0
            key = keys_by_setting[prebuild] if len(modes) == 1 else each
            calls[key] = dict(result.timings, whole_call_s=wall, prebuilt_worlds=result.stats["prebuilt_worlds"],
                              accepted=result.summary()["accepted"], worlds=result.stats["worlds"],
                              label=labels[prebuild] if len(modes) == 1 else f"{each} tries")
    if len(calls) > 1:
        keys = ["prepare_s", "prebuild_s", "env_build_s", "simulate_s", "input_metrics_wait_s", "metrics_s",
                "whole_call_s", "worlds", "accepted"]
        print(_report.format_table(["stage (s)"] + [c["label"] for c in calls.values()],
                                   [[k] + [c[k] for c in calls.values()] for k in keys]))
    tm = result.timings
    summary = result.summary()
    workers = result.stats["workers"]
    host = f"{workers} process" + ("es" if workers > 1 else "")
    rows = [(f"prepare ({host})", tm["prepare_s"]), ("  of which humanoid worlds prebuilt (--prebuild-worlds)", tm["prebuild_s"]),
            ("env build", tm["env_build_s"]), ("simulate", tm["simulate_s"]),
            ("input metrics, waited for after simulate", tm["input_metrics_wait_s"]),
            (f"metrics + selection ({host})", tm["metrics_s"]), ("whole refine call", wall)]
    print(f"{len(motions)} clips, {motion_s:.0f} s of motion, {result.stats['units']} simulated units in "
          f"{result.stats['worlds']} worlds (batch {args.batch}), {_report.card_name(args.device)}")
    print(_report.format_table(["stage", "seconds", "x real time"],
                               [[name, s, f"{motion_s / s:,.0f}" if s > 0 else "-"] for name, s in rows]))
    print(f"per-clip work of the host stages, summed over clips ({host}): prepare {tm['prepare_compute_s']:.2f} s, "
          f"input metrics {tm['input_metrics_compute_s']:.2f} s, selection and metrics {tm['metrics_compute_s']:.2f} s")
    sim_factor, total_factor = motion_s / tm["simulate_s"], motion_s / wall
    print(f"simulation {sim_factor:,.0f}x real time, whole call {total_factor:,.0f}x "
          f"(target >= {TARGET_FACTOR:,.0f}x); IFR {summary.get('ifr')}")
    if retry_summary(result):
        print(f"{retry_summary(result)}; every stage's seconds above include the tries")
    passes = result.stats.get("pass_timings") or []
    if len(passes) > 1:
        keys = ["clips", "prepare_s", "env_build_s", "simulate_s", "metrics_s", "total_s"]
        print(_report.format_table(["pass"] + keys, [[f"try {k}" if k else "first"] + [p[key] for key in keys]
                                                     for k, p in enumerate(passes)]))
    parts = result.stats.get("simulate_parts") or {}
    if parts:
        loop_s = tm["simulate_s"] - sum(parts.get(k, 0.0) for k in ("start_s", "first_step_s", "download_s"))
        later = parts["steps"] - parts["batches"]
        parts = dict(parts, rest_s=loop_s, rest_ms_per_step=loop_s / max(1, later) * 1e3)
        print(_report.format_table(["refine's simulate stage", "seconds"], [
            ["env.start_clips", parts["start_s"]], ["first step of each batch (graph capture on CUDA)", parts["first_step_s"]],
            [f"the other {later} steps ({parts['rest_ms_per_step']:.2f} ms each)", loop_s],
            ["trajectory to the host, split into clips", parts["download_s"]]]))
    decomposition = step_decomposition(motions, policy, args.device, result.stats["worlds"], result.stats["units"],
                                       tm["simulate_s"]) if args.decompose else None
    _report.write_result(args.name, {
        "benchmark": "refine_speed", **_report.environment(args.device), "clips": len(motions), "motion_s": motion_s,
        "batch": args.batch, "refine_workers": workers, "chunk_s": args.chunk_seconds,
        "chunk_overlap_s": args.chunk_overlap_seconds, "units": result.stats["units"], "worlds": result.stats["worlds"], "generate_s": gen_s, "timings_s": dict(tm, whole_call_s=wall),
        "simulation_x_realtime": sim_factor, "whole_call_x_realtime": total_factor, "target_x_realtime": TARGET_FACTOR,
        "summary": summary, "simulate_parts": parts, "step_decomposition": decomposition,
        "prebuild_worlds": args.prebuild_worlds, "dense_mass_factor": policy.env_config.dense_mass_factor, "calls": calls, "retries": retries, "retry_mode": mode,
        "retried_clips": result.stats.get("retried_clips"), "retry_accepted": result.stats.get("retry_accepted"),
        "pass_timings": passes})
    return 0


def step_decomposition(motions, policy, device: str, worlds: int, units: int, simulate_s: float) -> dict:
    """Milliseconds per policy step of an env of ``worlds`` worlds (refine's settings) on the first clips,
    for as many steps as the longest clip has: ``env_only`` (zero actions), ``with_policy`` (the policy's
    mean action each step), ``as_refine`` (also copying body_q into a (steps, N, B, 7) buffer each step,
    as ``refine._simulate_batch`` does), ``env_only_restarting`` (zero actions with auto-reset: a failed world
    restarts at its clip's first frame instead of simulating a fallen humanoid on), each with the constraint
    solver's load (``solver_load``: iterations of the slowest world and the mean, and constraint rows, sampled after every
    step; ``_solver_load``);
    beside refine's own simulate time per step (``refine``, its simulate seconds over its batches' full steps:
    too low where a batch stopped early, all its worlds done). Printed as a table; returned for the JSON."""
    import numpy as np
    import torch
    import warp as wp

    reference = _refine_env.refine_reference(motions[:min(worlds, len(motions))], policy)
    env = _refine_env.refine_env(reference, policy, worlds, device)
    n, b = env.world_count, env.body_count
    steps = int(reference.clip_length.max()) - 1
    start = np.arange(n) % reference.clip_count
    zero = torch.zeros((n, env.action_size), device=env.obs.device)
    body = torch.empty((steps, n, b, 7), dtype=torch.float32, device=env.obs.device)

    def sync():
        if env.obs.device.type == "cuda":
            torch.cuda.synchronize(env.obs.device)

    loads = {}

    def timed(policy_on: bool, copy: bool, name: str) -> float:
        obs = env.start_clips(start)
        env.step(zero)  # graph capture outside the timing
        obs = env.start_clips(start)
        load = _solver_load.SolverLoad(env.worlds.solver, steps)
        sync()
        t = time.perf_counter()
        for k in range(steps):
            obs, _, _ = env.step(policy.act(obs) if policy_on else zero)
            load.sample()
            if copy:
                body[k] = wp.to_torch(env.state.body_q).view(n, b, 7)
        sync()
        ms = (time.perf_counter() - t) / steps * 1e3
        loads[name] = load.summary()
        return ms

    out = {"worlds": n, "steps": steps, "env_only_ms": timed(False, False, "env_only"),
           "with_policy_ms": timed(True, False, "with_policy"), "as_refine_ms": timed(True, True, "as_refine")}
    # the same zero-action stepping, but a world that fails (or reaches its clip's end) restarts at its clip's first
    # frame, as in training and the env benchmark, instead of going on simulating a fallen humanoid as refine does
    del env
    env = _refine_env.refine_env(reference, policy, worlds, device, auto_reset=True)
    out["env_only_restarting_ms"] = timed(False, False, "env_only_restarting")
    out["solver_load"] = loads
    batches = max(1, -(-units // n))
    out["refine_ms"] = simulate_s / (batches * steps) * 1e3
    def row(name, key):
        ld = loads.get(key[:-3])
        cells = ("solver_iterations_max_per_step", "solver_iterations_mean", "constraint_rows_mean")
        return [name, out[key], f"{n / out[key] * 1e3:,.0f}", *("-" if ld is None else f"{ld[c]:.1f}" for c in cells)]

    print(_report.format_table(["stepping (worlds %d, %d steps)" % (n, steps), "ms/step", "world-steps/s",
                                "solver its (slowest world)", "solver its (mean)", "constraint rows (mean)"],
                               [row(name, key) for name, key in (
                                   ("env.step alone", "env_only_ms"), ("+ policy", "with_policy_ms"),
                                   ("+ trajectory copy (refine's loop)", "as_refine_ms"),
                                   ("env.step alone, failed worlds restart", "env_only_restarting_ms"),
                                   ("refine's simulate stage", "refine_ms"))]))
    return out


if __name__ == "__main__":
    raise SystemExit(main())
