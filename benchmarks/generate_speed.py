"""Speed of the procedural motion generator (issue 5): clips written per second, extrapolated to a set
of 10,000 clips of 10 s (target: under 5 minutes on CPU).

    python benchmarks/generate_speed.py --count 500 --workers 1 2
    python benchmarks/generate_speed.py --count 10000 --workers 16        # the full set, on a big CPU

For each worker count, generates ``--count`` clips of ``--seconds`` into a temporary directory with
``morph_warp.motion.procedural.dataset.generate_set`` (the code path of ``morph-warp generate``:
sample the spec, build and plant the motion, add artifacts, write the ``.npz``, write the manifest),
once clean and once with ``--artifacts random``, and times the whole call. The extrapolation to
10,000 clips is linear in the measured per-clip wall time (generation has no per-set warm-up beyond
process start). A single-process breakdown over the first ``--breakdown`` clips times the stages
separately. Writes ``benchmarks/results/<--name>.json``. The CPU and the load average at the start are
recorded: on a shared machine other work slows the numbers down.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import _report  # noqa: E402

TARGET_CLIPS = 10_000
TARGET_SECONDS = 300.0


def _breakdown(count: int, seconds: float, fps: float, seed: int) -> dict:
    import numpy as np

    from morph_warp.motion.artifacts import apply_artifacts, random_artifacts
    from morph_warp.motion.formats import write_motions
    from morph_warp.motion.procedural.compose import CATEGORIES, build_clip, clip_rng, sample_spec

    stages = {"sample_spec": 0.0, "build_and_plant": 0.0, "artifacts": 0.0, "write_npz": 0.0}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(count):
            t0 = time.perf_counter()
            rng = clip_rng(seed, i)
            spec = sample_spec(rng, CATEGORIES[int(rng.integers(len(CATEGORIES)))], seconds, fps)
            t1 = time.perf_counter()
            motion = build_clip(spec, name=f"c{i}")
            t2 = time.perf_counter()
            art_rng = np.random.default_rng([seed, i, 1])
            chosen = random_artifacts(art_rng, 0.0)
            noisy = apply_artifacts(motion, chosen, art_rng)
            t3 = time.perf_counter()
            write_motions(Path(tmp) / f"c{i}.npz", [noisy], format="ours")
            t4 = time.perf_counter()
            for key, dt in zip(stages, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
                stages[key] += dt
    return {k: 1000.0 * v / count for k, v in stages.items()}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--count", type=int, default=500, help="clips per measurement")
    parser.add_argument("--seconds", type=float, default=10.0, help="clip duration")
    parser.add_argument("--fps", type=float, default=30.0)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="worker counts to measure")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--breakdown", type=int, default=100, help="clips in the single-process stage breakdown")
    parser.add_argument("--name", default="generate_speed", help="results file name (benchmarks/results/NAME.json)")
    args = parser.parse_args(argv)

    from morph_warp.motion.procedural.dataset import SetConfig, generate_set

    env = _report.environment("cpu")
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    runs = []
    for workers in args.workers:
        for artifacts in ({}, "random"):
            with tempfile.TemporaryDirectory() as tmp:
                config = SetConfig(out=Path(tmp) / "set", count=args.count, seed=args.seed, seconds=args.seconds,
                                   fps=args.fps, artifacts=artifacts)
                start = time.perf_counter()
                manifest = generate_set(config, workers=workers)
                wall = time.perf_counter() - start
                size = sum(f.stat().st_size for f in (Path(tmp) / "set").rglob("*") if f.is_file())
            frames = sum(c["frames"] for c in manifest["clips"])
            per_clip = wall / args.count
            runs.append({
                "workers": workers,
                "artifacts": "random" if artifacts else "none",
                "clips": args.count,
                "frames": frames,
                "wall_s": wall,
                "clips_per_s": args.count / wall,
                "ms_per_clip": 1000.0 * per_clip,
                "extrapolated_10k_s": per_clip * TARGET_CLIPS,
                "meets_target": per_clip * TARGET_CLIPS < TARGET_SECONDS,
                "bytes_per_clip": size / args.count,
            })
            print(f"workers {workers}, artifacts {runs[-1]['artifacts']}: {args.count} clips in {wall:.1f} s "
                  f"-> 10k clips in {per_clip * TARGET_CLIPS:.0f} s", flush=True)
    breakdown = _breakdown(args.breakdown, args.seconds, args.fps, args.seed)
    best = min(runs, key=lambda r: r["extrapolated_10k_s"])
    payload = {
        **env,
        "cores_available": cores,
        "load_average_at_start": list(load) if load else None,
        "seconds_per_clip": args.seconds,
        "fps": args.fps,
        "target": {"clips": TARGET_CLIPS, "seconds": TARGET_SECONDS},
        "runs": runs,
        "best": best,
        "single_process_ms_per_clip": breakdown,
        "note": "extrapolated_10k_s = measured wall time per clip x 10,000 (linear; the manifest write is a "
                "negligible share); measured on the CPU named above with the load average shown",
    }
    path = _report.write_result(args.name, payload)
    rows = [[r["workers"], r["artifacts"], r["clips"], r["wall_s"], r["clips_per_s"], r["ms_per_clip"],
             r["extrapolated_10k_s"], "yes" if r["meets_target"] else "no"] for r in runs]
    print(_report.format_table(["workers", "artifacts", "clips", "wall s", "clips/s", "ms/clip", "10k clips s",
                                "< 300 s"], rows))
    print("single process, ms per clip: " + ", ".join(f"{k} {v:.2f}" for k, v in breakdown.items()))
    print(f"cores available {cores}, load average {load}; wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
