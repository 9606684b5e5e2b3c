"""What the constraint solver's stopping rule costs and changes: refine one set of clips with one policy under several
``newton.solvers.SolverMuJoCo`` options (its ``tolerance``, ``iterations`` ...), side by side.

    python benchmarks/solver_tolerance.py --checkpoint assets/default_policy.pt --motions data/mdm_dance data/mdm_text \
        --options '{}' '{"tolerance": 1e-6}' '{"tolerance": 1e-4}' --name solver_tolerance_shared_cpu

MuJoCo Warp's solver iterates until every world of the batch has converged (or its ``iterations`` cap), so on a GPU
a solver step costs about the iterations of the slowest world (``_solver_load``); Newton's default tolerance is 1e-8
on float32 arithmetic. For each option (merged over the policy's own ``env_config.solver_options``) this runs:

- ``pipeline.refine.refine_motions`` (one pass, no retries: the real code path) of all clips: accepted clips, MPJPE
  of the accepted, their refined motions' Penetrate / Float / Skate, the world-steps whose constraint capacity
  overflowed (contacts dropped), and per clip how far its refined body origins moved from the
  first option's (mean over the frames both simulated and the 24 bodies, mm);
- a rollout of the same clips from frame 0 with the policy's mean action, one world a clip, for at most ``--steps``
  policy steps, sampling the solver's load after every step: iterations of the slowest world (the GPU's cost) and
  the mean, constraint rows. Its ms per step is this machine's (on a CPU every world costs its own iterations).

Writes ``benchmarks/results/<--name>.json`` and prints a table.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import _refine_env  # noqa: E402
import _report  # noqa: E402
import _solver_load  # noqa: E402


def solver_options(text: str) -> dict:
    """One ``--options`` value: a JSON object of SolverMuJoCo keyword arguments (parsed as the CLI's JSON flags,
    e.g. ``--env.solver-options``)."""
    from morph_warp.cli.config_args import _parse_json_object

    return _parse_json_object(text)


def with_solver_options(policy, options: dict):
    """A copy of ``policy`` whose env config's solver options are its own updated by ``options``."""
    env_config = dataclasses.replace(policy.env_config,
                                     solver_options={**policy.env_config.solver_options, **options})
    return dataclasses.replace(policy, env_config=env_config)


def body_drift_mm(a, b) -> float:
    """Mean distance (mm) between two refined clips' body origins ((T, 24, 3) each) over the frames both have."""
    import numpy as np

    frames = min(len(a), len(b))
    return float(np.linalg.norm(a[:frames] - b[:frames], axis=-1).mean() * 1e3)


def rollout_load(motions, policy, device: str, steps: int) -> dict:
    """The solver's load and this machine's ms per step over a rollout of every clip from frame 0 (one world a
    clip, the policy's mean action, refine's env settings), at most ``steps`` policy steps."""
    import numpy as np
    import torch

    reference = _refine_env.refine_reference(motions, policy)
    env = _refine_env.refine_env(reference, policy, len(motions), device)
    steps = max(1, min(int(steps), int(reference.clip_length.max()) - 1))
    start = np.arange(env.world_count) % reference.clip_count
    obs = env.start_clips(start)
    load = _solver_load.SolverLoad(env.worlds.solver, steps)
    t = time.perf_counter()
    for _ in range(steps):
        obs, _, _ = env.step(policy.act(obs))  # act runs without autograd
        load.sample()
    if env.obs.device.type == "cuda":
        torch.cuda.synchronize(env.obs.device)
    ms = (time.perf_counter() - t) / steps * 1e3
    return {"steps": steps, "ms_per_step": ms, **load.summary()}


def refine_arm(motions, policy, device: str, batch, steps: int, baseline=None) -> tuple[dict, list]:
    """One arm: ``refine_motions`` of every clip with ``policy`` (one pass) and a :func:`rollout_load` of at most
    ``steps`` policy steps. Returns (record, the refined joints per clip): the record holds ``refine_s`` (wall
    seconds of the call), ``simulate_s`` (its simulate stage), ``summary`` (refine's), ``overflow_world_steps``,
    ``per_clip`` (accepted, MPJPE mm and the drift in mm of its refined body origins from ``baseline``'s, the
    refined joints of an earlier arm; None: from this arm's own, 0) and ``load``."""
    from morph_warp.pipeline.refine import refine_motions

    t = time.perf_counter()
    result = refine_motions(motions, policy, device=device, batch=batch)
    refine_s = time.perf_counter() - t
    joints = [c.refined_joints for c in result.clips]
    baseline = joints if baseline is None else baseline
    record = {"refine_s": refine_s, "simulate_s": result.timings["simulate_s"], "summary": result.summary(),
              "overflow_world_steps": int(result.stats.get("overflow_world_steps", 0)),
              "per_clip": {c.name: {"accepted": bool(c.accepted), "mpjpe_mm": round(float(c.mpjpe_mm), 1),
                                    "drift_mm": round(body_drift_mm(j, b), 2)}
                           for c, j, b in zip(result.clips, joints, baseline)},
              "load": rollout_load(motions, policy, device, steps)}
    return record, joints


def refined_metric(summary: dict, key: str) -> str:
    """A refine summary's metric ``key`` over the accepted clips' refined motions, as table text ("-" when none)."""
    value = (summary.get("refined_accepted") or {}).get(key)
    return "-" if value is None else f"{value:.2f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", default="assets/default_policy.pt",
                    help="policy checkpoint (training checkpoint or exported policy; default the bundled one)")
    ap.add_argument("--motions", nargs="+", required=True, help="motion files or directories")
    ap.add_argument("--options", nargs="+", type=solver_options, default=[{}],
                    help="SolverMuJoCo keyword arguments as JSON objects, one per arm; the first is the baseline the "
                         "drift is measured from (default: '{}', the policy's own)")
    ap.add_argument("--device", default="cpu", help="simulation and policy device (default cpu)")
    ap.add_argument("--batch", type=int, default=None, help="refine's parallel worlds (default: refine's default)")
    ap.add_argument("--steps", type=int, default=300, help="most policy steps of each load rollout (default 300)")
    ap.add_argument("--name", default="solver_tolerance", help="results file benchmarks/results/NAME.json")
    args = ap.parse_args(argv)
    if args.steps < 1:
        ap.error("--steps must be at least 1")

    import warp as wp

    from morph_warp.cli.common import expand_inputs
    from morph_warp.pipeline.policy import load_policy
    from morph_warp.pipeline.refine import read_inputs

    wp.config.log_level = wp.LOG_WARNING
    motions = read_inputs(expand_inputs(args.motions))
    base_policy = load_policy(args.checkpoint, device=args.device)
    arms, baseline = [], None
    for options in args.options:
        policy = with_solver_options(base_policy, options)
        record, joints = refine_arm(motions, policy, args.device, args.batch, args.steps, baseline)
        baseline = joints if baseline is None else baseline
        arms.append({"options": options, "solver_options": policy.env_config.solver_options, **record})

    rows = []
    for arm in arms:
        s, ld, clips = arm["summary"], arm["load"], arm["per_clip"].values()
        rows.append([json.dumps(arm["options"]), f"{s['accepted']}/{s['clips']}",
                     "-" if s.get("mpjpe_mm_accepted") is None else f"{s['mpjpe_mm_accepted']:.1f}",
                     refined_metric(s, "penetrate_mm"), refined_metric(s, "float_mm"), refined_metric(s, "skate_mm"),
                     f"{sum(c['drift_mm'] for c in clips) / len(clips):.1f}",
                     f"{ld['solver_iterations_max_per_step']:.2f}", f"{ld['solver_iterations_mean']:.2f}",
                     f"{ld['constraint_rows_mean']:.1f}", f"{arm['overflow_world_steps']:,}", f"{ld['ms_per_step']:.1f}",
                     f"{arm['refine_s']:.1f}"])
    _report.print_table(["solver options", "accepted", "MPJPE mm (accepted)", "Penetrate mm (accepted)", "Float mm (accepted)",
                         "Skate mm (accepted)",
                         "drift from first mm", "solver its (slowest world)", "solver its (mean)",
                         "constraint rows (mean)", "refine's overflowed world-steps", "ms/step (this machine)", "refine s"],
                        rows)
    payload = {"benchmark": "solver_tolerance", **_report.environment(args.device),
               "settings": {"checkpoint": Path(args.checkpoint).name, "motions": args.motions, "device": args.device,
                            "batch": args.batch, "steps": args.steps},
               "arms": arms}
    print(f"wrote {_report.write_result(args.name, payload)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
