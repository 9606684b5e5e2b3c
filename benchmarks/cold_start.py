"""A user's first `morph-warp refine` on a new machine: what the Warp kernel compiles of a cold cache cost.

    python benchmarks/cold_start.py --device cuda

``--cold`` times (default 1) a fresh Python process with an empty Warp kernel cache (and an empty CUDA driver
cache) refines the bundled sample (``assets/samples``) with the bundled policy on ``--device``; then, with
``--warm`` (default on), a process on the cache the last one left: the floor a second run sees. Each reports its
stages: imports, policy and clip loading, env build (modules launched while building compile here), the first
simulated step (graph capture on CUDA and the kernels launched first there, among them MuJoCo Warp's per-model
ones, which exist only once the model does), the rest of the refine call and the process's whole wall time. The
processes run one after another, so each has the machine to itself.
Writes ``benchmarks/results/<--name>.json`` (default ``cold_start``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import _report  # noqa: E402


def child(device: str, checkpoint: str | None = None) -> dict:
    """Refine the bundled sample once in this process with ``checkpoint`` (None: the bundled policy); the stages'
    wall seconds (device synchronised)."""
    t0 = time.perf_counter()
    from morph_warp.assets import asset_path
    from morph_warp.pipeline.policy import bundled_checkpoint, load_policy
    from morph_warp.pipeline.refine import read_inputs, refine_motions

    t_import = time.perf_counter()
    policy = load_policy(checkpoint or bundled_checkpoint(), device=device)
    sample = sorted(asset_path("samples").glob("*.npy"))
    motions = read_inputs(sample)
    t_load = time.perf_counter()
    result = refine_motions(motions, policy, device=device, workers=1)
    t_end = time.perf_counter()
    parts = result.stats.get("simulate_parts", {})
    return {
        "import_s": t_import - t0, "load_s": t_load - t_import, "prepare_s": result.timings["prepare_s"],
        "env_build_s": result.timings["env_build_s"], "first_step_s": parts.get("first_step_s"),
        "simulate_s": result.timings["simulate_s"], "select_s": result.timings["metrics_s"],
        "refine_s": t_end - t_load, "in_process_s": t_end - t0, "clips": len(motions),
        "accepted": int(sum(c.accepted for c in result.clips)),
    }


def run_child(device: str, cache: Path, checkpoint: str | None = None) -> dict:
    """A child process on the Warp cache ``cache``; its stages plus the process's wall seconds."""
    env = dict(os.environ, WARP_CACHE_PATH=str(cache / "warp"), CUDA_CACHE_PATH=str(cache / "cuda"))
    started = time.perf_counter()
    command = [sys.executable, __file__, "--child", "--device", device]
    if checkpoint:
        command += ["--checkpoint", checkpoint]
    out = subprocess.run(command, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - started
    if out.returncode != 0:
        raise SystemExit(f"the child process failed:\n{out.stderr[-4000:]}")
    record = json.loads(out.stdout.strip().splitlines()[-1])
    record.update(process_s=wall)
    return record


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="cpu", help="simulation and policy device (default cpu)")
    ap.add_argument("--cold", type=int, default=1, help="runs on empty caches (default 1)")
    ap.add_argument("--no-warm", dest="warm", action="store_false",
                    help="skip the run on the cache the last cold run left")
    ap.add_argument("--name", default="cold_start", help="result file name (default cold_start)")
    ap.add_argument("--checkpoint", default=None,
                    help="policy to refine with (default: the bundled one), e.g. an earlier bundled policy to compare "
                         "its cost side by side")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.device, args.checkpoint)))
        return 0
    if args.cold < 1:
        ap.error("--cold must be >= 1")
    if args.checkpoint and not Path(args.checkpoint).is_file():
        ap.error(f"--checkpoint {args.checkpoint}: no such file")
    rows, records = [], []
    with tempfile.TemporaryDirectory(prefix="cold_start_") as tmp:
        runs = [(Path(tmp) / f"c{i}", "cold") for i in range(args.cold)]
        if args.warm:
            runs.append((runs[-1][0], "warm"))
        for cache, state in runs:
            r = run_child(args.device, cache, args.checkpoint)
            r["cache"] = state
            records.append(r)
            rows.append([state, r["import_s"], r["env_build_s"], r["first_step_s"], r["refine_s"], r["process_s"]])
            print(f"{state}: {r['process_s']:.1f} s", flush=True)
    header = ["cache", "import s", "env build s", "first step s", "refine call s", "process s"]
    _report.print_table(header, rows)
    path = _report.write_result(args.name, {**_report.environment(args.device), "device": args.device,
                                            "checkpoint": args.checkpoint or "bundled", "runs": records})
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
