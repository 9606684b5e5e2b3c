"""Which kinds of motion does a policy refine? Imitation selection per motion category of a procedural set.

    python benchmarks/refine_by_category.py --manifest HELD/manifest.json \
        --report bundled=refine_held_bundled.json --report new=refine_held.json --name refine_held_by_category

``--manifest`` is the ``manifest.json`` that ``morph-warp generate`` writes beside its clips (clip name ->
category); each ``--report`` is the ``--json`` report of a ``morph-warp refine`` of those clips (or of some of
them), named for the table. Prints, per category and report, the clips accepted of those refined and the mean
MPJPE of the accepted ones, and writes ``benchmarks/results/<--name>.json``. With ``--train-manifest`` (the
training set's ``manifest.json``) a column counts each category's clips in training.

A ``--report`` may also be a training run's evaluation: its ``metrics.json`` (``last_eval``) or a curve file of
``benchmarks/results`` (``final_eval_per_clip``). Its clips count as accepted when imitated to the end from frame 0,
with the MPJPE of their evaluation. The shared clips of a training set are in no manifest: ``--other shared`` counts
such clips under that name instead of stopping.

    python benchmarks/refine_by_category.py --manifest PROC/manifest.json --report kl10=RUN/metrics.json \
        --other shared --name train_eval_by_category
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import _report  # noqa: E402


def categories(manifest: dict) -> dict[str, str]:
    """Clip name -> category of a ``morph-warp generate`` manifest."""
    return {clip["name"]: clip["category"] for clip in manifest["clips"]}


def as_refine_report(doc: dict) -> dict:
    """``doc`` as a refine report (``{"clips": [{"name", "accepted", "mpjpe_mm"}, ...]}``): a refine ``--json``
    report as it is; a training evaluation (``metrics.json``'s ``last_eval["eval/per_clip"]`` or a curve file's
    ``final_eval_per_clip``, name -> [completed 0/1, MPJPE mm, share of frames survived]) with "accepted" for
    imitated to the end. (A ``metrics.json`` has a ``clips`` count too: only a list of clips is a refine report.)"""
    if isinstance(doc.get("clips"), list):
        return doc
    per_clip = doc["final_eval_per_clip"] if "final_eval_per_clip" in doc else doc["last_eval"]["eval/per_clip"]
    return {"clips": [{"name": name, "accepted": bool(v[0]), "mpjpe_mm": float(v[1])} for name, v in per_clip.items()]}


def by_category(report: dict, category_of: dict[str, str], other: str | None = None) -> dict[str, dict]:
    """Per category of ``category_of``: ``clips`` refined, ``accepted``, ``mpjpe_mm_accepted`` (mean, None when none
    was accepted) of a refine report's clips. A clip the manifest does not name counts under ``other``; with
    ``other`` None it is a ValueError."""
    rows: dict[str, dict] = collections.defaultdict(lambda: {"clips": 0, "accepted": 0, "_errors": []})
    for clip in report["clips"]:
        if clip["name"] not in category_of and other is None:
            raise ValueError(f"clip {clip['name']!r} of the report is not in the manifest")
        row = rows[category_of.get(clip["name"], other)]
        row["clips"] += 1
        if clip["accepted"]:
            row["accepted"] += 1
            row["_errors"].append(float(clip["mpjpe_mm"]))
    out = {}
    for name, row in rows.items():
        errors = row.pop("_errors")
        out[name] = {**row, "mpjpe_mm_accepted": sum(errors) / len(errors) if errors else None}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--manifest", required=True, type=Path, help="manifest.json of the refined procedural clips")
    ap.add_argument("--report", required=True, action="append", type=_report.named_path, metavar="NAME=PATH",
                    help="a refine --json report of those clips, or a training run's metrics.json or curve file "
                         "(accepted: imitated to the end), named for the table (repeatable)")
    ap.add_argument("--other", default=None, metavar="NAME",
                    help="count clips the manifest does not name (e.g. a training set's shared clips) under NAME "
                         "(default: such a clip is an error)")
    ap.add_argument("--train-manifest", type=Path, default=None,
                    help="manifest.json of the procedural training clips: adds their count per category")
    ap.add_argument("--name", default="refine_by_category", help="results file benchmarks/results/NAME.json")
    args = ap.parse_args(argv)

    category_of = categories(json.loads(args.manifest.read_text()))
    try:
        tables = {name: by_category(as_refine_report(json.loads(path.read_text())), category_of, args.other)
                  for name, path in args.report}
    except ValueError as err:
        print(f"error: {err} (--other NAME counts such clips)", file=sys.stderr)
        return 2
    trained = (collections.Counter(categories(json.loads(args.train_manifest.read_text())).values())
               if args.train_manifest else None)
    first = next(iter(tables.values()))
    every = set().union(*tables.values())
    # the first report's weakest categories first; categories only the other reports have, last
    order = sorted(every, key=lambda c: (first[c]["accepted"] / first[c]["clips"] if c in first else 2.0, c))
    header = ["category"] + (["in training"] if trained is not None else [])
    for name in tables:
        header += [f"{name} accepted", f"{name} MPJPE mm"]
    rows = []
    for cat in order + ["all"]:
        row = [cat] + ([sum(trained.values()) if cat == "all" else trained.get(cat, 0)] if trained is not None else [])
        for table in tables.values():
            cells = list(table.values()) if cat == "all" else [table.get(cat, {"clips": 0, "accepted": 0})]
            clips = sum(c["clips"] for c in cells)
            accepted = sum(c["accepted"] for c in cells)
            weighted = [c["mpjpe_mm_accepted"] * c["accepted"] for c in cells if c["accepted"]]
            row += [f"{accepted}/{clips}", f"{sum(weighted) / accepted:.1f}" if accepted else "-"]
        rows.append(row)
    _report.print_table(header, rows)
    _report.write_result(args.name, {
        "reports": {name: str(path) for name, path in args.report},
        "training_clips_per_category": dict(trained) if trained is not None else None,
        "by_category": tables,
        "environment": _report.environment("cpu"),
    })
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
