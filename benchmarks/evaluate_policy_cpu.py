"""A trained policy's CPU evaluation, the one each bundling decision in benchmarks/RESULTS.md reads: refine the shared
clips, 8 clean walks and 200 held-out procedural clips, then the shared clips in 9 rigid placements.

    python benchmarks/evaluate_policy_cpu.py --checkpoint OUT/best_policy.pt --name stiff_418 --data DATA \
        [--baseline stiff3c_604] [--work DIR]

Runs, each as a user would (the CLI and the benchmark scripts, in subprocesses):
- ``morph-warp refine`` of DATA/mdm_dance + DATA/mdm_text, of the walks (``morph-warp generate --count 8 --labels walk
  --artifacts none --seed 7``) and of the held-out clips (``--count 200 --artifacts random --clean-share 0.5 --seed 2``),
  generated into ``--work`` unless there: ``benchmarks/results/refine_{shared,walks,held200}_cpu_NAME.json``;
- ``benchmarks/acceptance_spread.py`` on the shared clips with ``--repeats 4`` and ``--repeats 5 --seed 1``:
  ``acceptance_spread_shared_cpu_NAME{,_seed1}.json`` (the mean over the 10 placements is the one the rules use);
- ``benchmarks/refine_by_category.py`` of the held-out report, beside ``--baseline``'s: ``refine_by_category_NAME.json``.
The files name the data folder ``data``, the generated sets ``HELD`` and ``WALKS``, the rest of ``--work`` ``OUT``, the
checkpoint's folder ``CKPT`` (outside this checkout), and paths in this checkout relative to it. Prints a table of every set beside ``--baseline``'s files where they exist. About 20 minutes on a
2-core CPU for a 240 Hz policy.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RESULTS = HERE / "results"
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import _report  # noqa: E402

SETS = {"walks": ["--count", "8", "--labels", "walk", "--artifacts", "none", "--seed", "7"],
        "held": ["--count", "200", "--artifacts", "random", "--clean-share", "0.5", "--seed", "2"]}
"""``morph-warp generate`` flags of the two procedural test sets of benchmarks/RESULTS.md."""
REFINED_SETS = ("shared", "walks", "held200")
SPREADS = ((["--repeats", "4"], ""), (["--repeats", "5", "--seed", "1"], "_seed1"))
"""``acceptance_spread.py`` flags and results-name suffix of the two spreads: 1 + 4 and 1 + 5 placements."""


def refine_name(set_name: str, label: str) -> str:
    """Results-file name (no ``.json``) of the CPU refine report of ``set_name`` by the policy ``label``."""
    return f"refine_{set_name}_cpu_{label}"


def spread_name(label: str, suffix: str) -> str:
    """Results-file name of one of the policy ``label``'s placement spreads of the shared clips."""
    return f"acceptance_spread_shared_cpu_{label}{suffix}"


def sanitize(text: str, replacements: list[tuple[str, str]]) -> str:
    """``text`` with each path ``old`` replaced by ``new`` where it stands as a whole (followed by "/", a quote, a comma,
    a space, "=" or the end), the longest paths first so that a folder inside another keeps its own name."""
    for old, new in sorted(replacements, key=lambda r: len(r[0]), reverse=True):
        if old.strip("/"):
            text = re.sub(re.escape(old) + r'(?=[/"\',\s=]|$)', lambda _: new, text)
    return text


def set_summary(report: dict) -> dict:
    """What the table shows of a ``morph-warp refine --json`` report: accepted of clips, MPJPE of the accepted (mm),
    Penetrate, Float and Skate of the accepted refined clips (mm), and the call's seconds."""
    s = report["summary"]
    refined = s.get("refined_accepted") or {}
    return {"accepted": s["accepted"], "clips": s["clips"], "mpjpe_mm": s.get("mpjpe_mm_accepted"),
            **{k: refined.get(k) for k in ("penetrate_mm", "float_mm", "skate_mm")},
            "seconds": report.get("timings", {}).get("total_s")}


def placements_mean(spreads: list[dict]) -> float:
    """Mean accepted count over the placements of ``acceptance_spread`` results of one policy and set, the set as
    given counted once (each result's first repeat is the set as given)."""
    counts = list(spreads[0]["accepted_per_repeat"])
    for more in spreads[1:]:
        counts += more["accepted_per_repeat"][1:]
    return sum(counts) / len(counts)


def _run(cmd: list[str]) -> None:
    print("+", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)


def _load(name: str) -> dict | None:
    path = RESULTS / f"{name}.json"
    return json.loads(path.read_text()) if path.is_file() else None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", type=Path, default=None, help="the policy (exported policy or training checkpoint)")
    ap.add_argument("--name", required=True, help="suffix of the results files, e.g. stiff_418")
    ap.add_argument("--data", type=Path, default=None, help="folder holding the shared clips (mdm_dance/, mdm_text/)")
    ap.add_argument("--baseline", default=None, help="suffix of an earlier policy's files to show beside (e.g. stiff3c_604)")
    ap.add_argument("--work", type=Path, default=None, help="folder for the generated sets and refined files (default: a new temporary one)")
    ap.add_argument("--table-only", action="store_true", help="run nothing: print the table of the results files already there")
    args = ap.parse_args(argv)
    if not args.table_only:
        if args.checkpoint is None or args.data is None:
            ap.error("--checkpoint and --data are needed (unless --table-only)")
        for sub in ("mdm_dance", "mdm_text"):
            if not (args.data / sub).is_dir():
                ap.error(f"{args.data} has no {sub}/")
        evaluate(args)
    print_table(args.name, args.baseline)
    return 0


def evaluate(args) -> None:
    """Generate the sets, run the refines, spreads and split by category, and sanitize the files written."""
    work = (args.work or Path(tempfile.mkdtemp(prefix="evaluate_policy_"))).resolve()
    data, ckpt = args.data.resolve(), args.checkpoint.resolve()
    py, cli = sys.executable, [sys.executable, "-m", "morph_warp"]
    for set_name, flags in SETS.items():
        if not (work / set_name / "manifest.json").is_file():
            _run([*cli, "generate", "--out", str(work / set_name), *flags])
    shared = [str(data / "mdm_dance"), str(data / "mdm_text")]
    inputs = {"shared": shared, "walks": [str(work / "walks" / "clips")], "held200": [str(work / "held" / "clips")]}
    written = []
    for set_name, paths in inputs.items():
        written.append(refine_name(set_name, args.name))
        _run([*cli, "refine", *paths, str(work / f"refined_{set_name}.npz"), "--checkpoint", str(ckpt), "--device", "cpu",
              "--json", str(RESULTS / f"{written[-1]}.json")])
    spread_set = f"shared={shared[0]},{shared[1]}"
    for extra, suffix in SPREADS:
        written.append(spread_name(args.name, suffix))
        _run([py, str(HERE / "acceptance_spread.py"), "--checkpoint", f"{args.name}={ckpt}", "--set", spread_set, *extra,
              "--name", written[-1]])
    held_reports = [(label, RESULTS / f"{refine_name('held200', label)}.json") for label in (args.baseline, args.name) if label]
    written.append(f"refine_by_category_{args.name}")
    _run([py, str(HERE / "refine_by_category.py"), "--manifest", str(work / "held" / "manifest.json"),
          *[x for label, path in held_reports if path.is_file() for x in ("--report", f"{label}={path}")],
          "--name", written[-1]])

    replacements = [(str(work / "held"), "HELD"), (str(work / "walks"), "WALKS"), (str(work), "OUT"), (str(data), "data")]
    if ROOT not in ckpt.parents:
        replacements.append((str(ckpt.parent), "CKPT"))
    for name in written:
        path = RESULTS / f"{name}.json"
        path.write_text(sanitize(path.read_text(), replacements).replace(str(ROOT) + "/", ""))


def print_table(name: str, baseline: str | None) -> None:
    """Every set of ``name``'s results files (and ``baseline``'s, first), one row each."""
    rows = []
    for label in [baseline, name] if baseline else [name]:
        for set_name in REFINED_SETS:
            report = _load(refine_name(set_name, label))
            if report is None:
                continue
            s = set_summary(report)
            rows.append([label, set_name, f"{s['accepted']}/{s['clips']}", s["mpjpe_mm"], s["penetrate_mm"], s["float_mm"],
                         s["skate_mm"], s["seconds"]])
        spreads = [_load(spread_name(label, suffix)) for _, suffix in SPREADS]
        if all(spreads):
            rows.append([label, "shared, 10 placements", placements_mean([r["results"][0] for r in spreads]),
                         "-", "-", "-", "-", "-"])
    _report.print_table(["policy", "set", "accepted", "MPJPE mm", "Penetrate mm", "Float mm", "Skate mm", "seconds"], rows)


if __name__ == "__main__":
    raise SystemExit(main())
