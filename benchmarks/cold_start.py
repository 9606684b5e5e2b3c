"""A user's first `morph-warp refine` on a new machine: the Warp kernel compiles of a cold cache, with the step's
modules compiled one after another on first launch against in parallel up front (``sim.kernel_preload``).

    python benchmarks/cold_start.py --device cuda --workers 0 8

For each ``--workers`` value W, a fresh Python process with an empty Warp kernel cache (and an empty CUDA driver
cache) refines the bundled sample (``assets/samples``) with the bundled policy on ``--device`` at
``MORPH_WARP_COMPILE_WORKERS=W`` (0: no preload, the lazy compiles of before) and reports its stages: imports,
policy and clip loading, env build (where the preload runs), the first simulated step (graph capture on CUDA and
MuJoCo Warp's per-model kernels, which exist only once the model does), the rest of the refine call and the
process's whole wall time. Then, with ``--warm`` (default on), the last variant again on its now warm cache: the
floor a second run sees. The variants run one after another, so each has the machine to itself.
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


def child(device: str) -> dict:
    """Refine the bundled sample once in this process; the stages' wall seconds (device synchronised)."""
    t0 = time.perf_counter()
    from morph_warp.pipeline.policy import bundled_checkpoint, load_policy
    from morph_warp.pipeline.refine import read_inputs, refine_motions

    t_import = time.perf_counter()
    policy = load_policy(bundled_checkpoint(), device=device)
    sample = sorted((Path(bundled_checkpoint()).parent / "samples").glob("*.npy"))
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


def run_variant(device: str, workers: int, cache: Path) -> dict:
    """A child process at ``workers`` on the Warp cache ``cache``; its stages plus the process's wall seconds."""
    env = dict(os.environ, MORPH_WARP_COMPILE_WORKERS=str(workers), WARP_CACHE_PATH=str(cache / "warp"),
               CUDA_CACHE_PATH=str(cache / "cuda"))
    started = time.perf_counter()
    out = subprocess.run([sys.executable, __file__, "--child", "--device", device], env=env,
                         capture_output=True, text=True)
    wall = time.perf_counter() - started
    if out.returncode != 0:
        raise SystemExit(f"the child at {workers} workers failed:\n{out.stderr[-4000:]}")
    record = json.loads(out.stdout.strip().splitlines()[-1])
    record.update(workers=workers, process_s=wall)
    return record


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="cpu", help="simulation and policy device (default cpu)")
    ap.add_argument("--workers", type=int, nargs="+", default=[0, 2],
                    help="MORPH_WARP_COMPILE_WORKERS of each cold run (0: no preload; default 0 2)")
    ap.add_argument("--no-warm", dest="warm", action="store_false",
                    help="skip the run on the last variant's warm cache")
    ap.add_argument("--name", default="cold_start", help="result file name (default cold_start)")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.device)))
        return 0
    if any(w < 0 for w in args.workers):
        ap.error("--workers must be >= 0")
    rows, records = [], []
    with tempfile.TemporaryDirectory(prefix="cold_start_") as tmp:
        runs = [(w, Path(tmp) / f"w{i}", "cold") for i, w in enumerate(args.workers)]
        if args.warm:
            runs.append((runs[-1][0], runs[-1][1], "warm"))
        for workers, cache, state in runs:
            r = run_variant(args.device, workers, cache)
            r["cache"] = state
            records.append(r)
            rows.append([f"{workers} ({state})", r["import_s"], r["env_build_s"], r["first_step_s"], r["refine_s"],
                         r["process_s"]])
            print(f"workers {workers} ({state}): {r['process_s']:.1f} s", flush=True)
    header = ["workers (cache)", "import s", "env build s", "first step s", "refine call s", "process s"]
    _report.print_table(header, rows)
    path = _report.write_result(args.name, {**_report.environment(args.device), "device": args.device,
                                            "runs": records})
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
