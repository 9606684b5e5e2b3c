"""Side-by-side training runs of `morph-warp train` with different settings, on one device at once.

    python benchmarks/train_sweep.py --out RUNS --minutes 6 --worlds 4096 --device cuda \\
        --motions data/mdm_dance data/mdm_text \\
        --config std05="--ppo.action-std 0.05 --ppo.learning-rate 2e-5 --ppo.desired-kl none" \\
        --config std02="--ppo.action-std 0.2 --ppo.learning-rate 1e-4"

Every ``--config NAME="FLAGS"`` is one `morph-warp train` process writing ``RUNS/NAME`` (log in
``RUNS/NAME/log.txt``); all get the same motions, worlds, seed and minutes and run concurrently, so
they share the device (their steps/s are each a share of it, not a standalone number). The first
config starts alone and the others follow once it has finished its first iteration, so only one
process compiles the kernels into the shared cache. Runs are compared at the last iteration every
run reached (``common_iteration``) and at their own end, over the mean of the 10 iterations up to
it: success rate (episodes reaching the clip end), episode length, MPJPE, reward, and the last
evaluation (every clip from frame 0 with the mean action; ``eval_every``) at or before it. The best
config is the one with the most clips completed in its last evaluation up to ``common_iteration``
(``--compare end``: up to its own end, i.e. after the same minutes, for runs whose iterations differ in
size), then the largest share of the clips' frames survived in it (``eval/survived``), then the lowest evaluation
MPJPE (without evaluations: highest success rate, then episode length;
the training statistics depend on the action noise, the evaluation does not). It is printed and
written to ``RUNS/best.txt``; the table goes to ``benchmarks/results/<--name>.json``, with each run's
per-clip result of its last evaluation (which clips were imitated to the end).
``lr@end`` is the learning rate after the last updates, ``lr_mean@end`` its mean over their Adam steps: with the
adaptive-KL rule the rate climbs and falls within every update, so the two differ several-fold.
``--resume`` continues every run that has a checkpoint for ``--minutes`` more (sweeps longer than
one device call); a config's ``--init POLICY`` and ``--init-critic-iterations N`` apply to its first call only (the
checkpoint records the start, and train refuses ``--init`` with ``--resume``).
"""

from __future__ import annotations

import argparse
import json
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import _report  # noqa: E402

KEYS = ("success_rate", "episode_length", "mpjpe_mm", "reward/total", "approx_kl", "learning_rate", "learning_rate_mean")
EVAL_KEYS = ("eval/completed", "eval/survived", "eval/mpjpe_mm")


def read_history(path: Path) -> list[dict]:
    """The iteration rows of a run's history.jsonl ([] when it has none yet)."""
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def window_means(rows: list[dict], upto: int, n: int = 10) -> dict:
    """Means of KEYS over the ``n`` rows ending at iteration ``upto`` (NaNs skipped; None when none)."""
    picked = [r for r in rows if upto - n < int(r["iteration"]) <= upto]
    out = {}
    for k in KEYS:
        vals = [float(r[k]) for r in picked if r.get(k) is not None and r[k] == r[k]]
        out[k] = sum(vals) / len(vals) if vals else None
    evals = [r for r in rows if int(r["iteration"]) <= upto and r.get("eval/completed") is not None]
    for k in EVAL_KEYS:
        out[k] = float(evals[-1][k]) if evals and evals[-1].get(k) is not None else None
    out["eval_iteration"] = int(evals[-1]["iteration"]) if evals else None
    return out


def read_metrics(path: Path) -> dict:
    """A run's metrics.json (written at the end of a run, Ctrl-C included); {} without one."""
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return {}


def with_final_eval(window: dict, metrics_path: Path) -> dict:
    """``window`` (of a run's end) with its evaluation keys taken from the run's final evaluation (metrics.json's
    ``last_eval``, made after the last iteration) when that is later than the last one in the history."""
    metrics = read_metrics(metrics_path)
    last, at = metrics.get("last_eval"), metrics.get("last_eval_iteration")
    if not last or at is None or (window["eval_iteration"] is not None and at <= window["eval_iteration"]):
        return window
    return {**window, **{k: last.get(k) for k in EVAL_KEYS}, "eval_iteration": int(at)}


def last_eval_per_clip(path: Path) -> dict | None:
    """{clip name: [completed 0/1, MPJPE mm]} of the run's last evaluation (its metrics.json), so that the results
    file tells which clips were imitated; None without it."""
    return (read_metrics(path).get("last_eval") or {}).get("eval/per_clip")


def pick_best(summary: dict, at: str = "common") -> str:
    """Name of the config with the most clips completed in its last evaluation up to the common iteration (``at``
    "common") or up to its own end (``at`` "end": the same minutes), then the largest share of the clips' frames
    survived in it, then the lowest evaluation MPJPE (after survival: a policy that falls early has a low MPJPE over
    its few frames); then (equal or no evaluations) the highest success rate and episode length."""
    def score(name):
        m = summary[name]["at_common" if at == "common" else "at_end"]
        mpjpe = m["eval/mpjpe_mm"]
        return (m["eval/completed"] or 0.0, m["eval/survived"] or 0.0,
                -mpjpe if mpjpe is not None else float("-inf"), m["success_rate"] or 0.0, m["episode_length"] or 0.0)
    return max(summary, key=score)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, type=Path, help="directory of the runs (one subdirectory per config)")
    ap.add_argument("--motions", nargs="+", required=True, help="motion files or directories (as for morph-warp train)")
    ap.add_argument("--config", action="append", required=True, metavar='NAME="FLAGS"',
                    help="one run: a name and the extra morph-warp train flags (repeat for each run)")
    ap.add_argument("--minutes", type=float, default=6.0, help="training minutes of every run (default 6)")
    ap.add_argument("--worlds", type=int, default=4096, help="worlds of every run (default 4096)")
    ap.add_argument("--device", default="cuda", help="device of every run (default cuda)")
    ap.add_argument("--seed", type=int, default=0, help="seed of every run (default 0)")
    ap.add_argument("--name", default="train_sweep", help="results file benchmarks/results/NAME.json")
    ap.add_argument("--compare", choices=("common", "end"), default="common",
                    help="pick the best at the last iteration every run reached (common; equal samples when the runs "
                         "collect the same steps per iteration) or at each run's end (end: equal minutes, for runs "
                         "whose iterations differ in size, e.g. --ppo.steps-per-env); default common")
    ap.add_argument("--resume", action="store_true",
                    help="continue every run that has OUT/NAME/checkpoint.pt (its log is appended to) for --minutes more")
    ap.add_argument("--report-only", action="store_true",
                    help="train nothing: compare the runs already in OUT/NAME (e.g. started by hand, or a sweep whose "
                         "device call was cut off) and write the table; --motions, --worlds and --minutes are recorded "
                         "as given, the flags as NAME=FLAGS say")
    args = ap.parse_args(argv)

    configs = {}
    for item in args.config:
        name, sep, flags = item.partition("=")
        if not sep or not name.isidentifier() or name in configs:
            ap.error(f"--config wants a new NAME=FLAGS, got {item!r}")
        configs[name] = shlex.split(flags)
    if args.report_only:
        missing = [name for name in configs if not (args.out / name / "history.jsonl").exists()]
        if missing:
            ap.error(f"--report-only: no history.jsonl for {', '.join(missing)} under {args.out}")
        codes = {name: None for name in configs}
    else:
        codes = launch(args, configs)
    return report(args, configs, codes)


START_ONLY_FLAGS = ("--init", "--init-critic-iterations")


def resume_flags(flags: list[str]) -> list[str]:
    """``flags`` without the options that only start a run (:data:`START_ONLY_FLAGS`, each with its value, given as
    ``--flag VALUE`` or ``--flag=VALUE``): a resumed run carries them in its checkpoint."""
    kept, skip = [], False
    for flag in flags:
        if skip:
            skip = False
        elif flag in START_ONLY_FLAGS:
            skip = True
        elif not flag.startswith(tuple(f + "=" for f in START_ONLY_FLAGS)):
            kept.append(flag)
    return kept


def launch(args, configs: dict[str, list[str]]) -> dict[str, int]:
    """Start one `morph-warp train` per config (the first alone until its first iteration), wait for all; exit codes."""
    args.out.mkdir(parents=True, exist_ok=True)
    procs = {}
    for i, (name, flags) in enumerate(configs.items()):
        run = args.out / name
        run.mkdir(parents=True, exist_ok=True)
        resume = args.resume and (run / "checkpoint.pt").exists()
        cmd = [sys.executable, "-m", "morph_warp", "train", "--motions", *args.motions, "--out", str(run),
               "--device", args.device, "--worlds", str(args.worlds), "--minutes", str(args.minutes),
               "--seed", str(args.seed), *(["--resume", *resume_flags(flags)] if resume else flags)]
        log = open(run / "log.txt", "a" if resume else "w")
        procs[name] = (subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT), cmd)
        print(f"started {name}: {shlex.join(cmd[2:])}", flush=True)
        if i == 0:  # let the first run compile the kernels alone
            rows_before = len(read_history(run / "history.jsonl"))
            while len(read_history(run / "history.jsonl")) <= rows_before and procs[name][0].poll() is None:
                time.sleep(2)
    def stop_runs(signum, frame):  # Ctrl-C or SIGTERM of the sweep: every run checkpoints and stops (as on its Ctrl-C)
        for p, _ in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
    signal.signal(signal.SIGINT, stop_runs)
    signal.signal(signal.SIGTERM, stop_runs)
    return {name: p.wait() for name, (p, _) in procs.items()}


def report(args, configs: dict[str, list[str]], codes: dict[str, int | None]) -> int:
    """Compare the runs (table on stdout, benchmarks/results/NAME.json, OUT/best.txt); 0 when every run exited 0
    (or none was started here)."""
    histories = {name: read_history(args.out / name / "history.jsonl") for name in configs}
    reached = [len(h) and int(h[-1]["iteration"]) for h in histories.values()]
    common = min(reached) if reached else 0
    summary = {}
    for name, rows in histories.items():
        last = int(rows[-1]["iteration"]) if rows else 0
        summary[name] = {"flags": shlex.join(configs[name]), "exit_code": codes[name], "iterations": last,
                         "env_steps": int(rows[-1]["env_steps"]) if rows else 0,
                         "at_common": window_means(rows, common),
                         "at_end": with_final_eval(window_means(rows, last), args.out / name / "metrics.json"),
                         "last_eval_per_clip": last_eval_per_clip(args.out / name / "metrics.json")}
    best = pick_best(summary, args.compare) if common else None
    if best:
        (args.out / "best.txt").write_text(best + "\n")

    head = ("config", "exit", "iters", "succ@c", "len@c", "mpjpe@c", "succ@end", "len@end", "mpjpe@end", "lr@end", "lr_mean@end",
            "eval_done@c", "eval_surv@c", "eval_mm@c", "eval_done@end", "eval_surv@end", "eval_mm@end")
    table = []
    for name, s in summary.items():
        c, e = s["at_common"], s["at_end"]
        f = (lambda v, spec: "-" if v is None else format(v, spec))
        table.append((name, "-" if s["exit_code"] is None else str(s["exit_code"]), str(s["iterations"]), f(c["success_rate"], ".3f"), f(c["episode_length"], ".1f"),
                      f(c["mpjpe_mm"], ".0f"), f(e["success_rate"], ".3f"), f(e["episode_length"], ".1f"),
                      f(e["mpjpe_mm"], ".0f"), f(e["learning_rate"], ".2e"),
                      f(e["learning_rate_mean"], ".2e"), f(c["eval/completed"], ".3f"),
                      f(c["eval/survived"], ".3f"), f(c["eval/mpjpe_mm"], ".0f"), f(e["eval/completed"], ".3f"),
                      f(e["eval/survived"], ".3f"), f(e["eval/mpjpe_mm"], ".0f")))
    widths = [max(len(r[i]) for r in [head, *table]) for i in range(len(head))]
    for r in [head, *table]:
        print("  ".join(v.rjust(w) for v, w in zip(r, widths)))
    print(f"common iteration {common}; best ({args.compare}): {best}")
    _report.write_result(args.name, {**_report.environment(args.device), "common_iteration": common, "best": best, "compared_at": args.compare,
                                     "worlds": args.worlds, "report_only": args.report_only,
                                     "minutes": args.minutes, "motions": args.motions, "runs": summary})
    return 0 if all(c in (0, None) for c in codes.values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
