"""``morph-warp doctor``: versions, devices, Warp kernel cache, and the bundled assets' checksums."""

from __future__ import annotations

import json
import sys

from morph_warp.cli.common import DefaultsHelpFormatter

HELP = "report versions, devices and the Warp kernel cache, and verify the bundled assets' checksums"


def add_parser(sub) -> None:
    p = sub.add_parser(
        "doctor",
        help=HELP,
        description=HELP + ". Exits 0 when every check passes, 2 with one line per failing check otherwise.",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument("--json", metavar="OUT", default=None, help="also write the report as JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    from morph_warp.atomic import write_text_atomic
    from morph_warp.cli.common import check_writable
    from morph_warp.doctor import format_report, run_doctor

    if args.json:
        check_writable(args.json, "--json")
    report = run_doctor()
    print(format_report(report))
    if args.json:
        write_text_atomic(args.json, json.dumps(report.to_dict(), indent=2) + "\n")
    for line in report.failures:
        print(f"morph-warp doctor: FAIL {line}", file=sys.stderr)
    return 0 if report.ok else 2
