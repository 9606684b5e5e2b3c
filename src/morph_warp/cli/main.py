"""Entry point of ``morph-warp``: parses the subcommand and turns bad input into exit code 2."""

from __future__ import annotations

import argparse
import sys

from morph_warp import __version__
from morph_warp.cli import (doctor_cmd, eval_cmd, generate_cmd, generator_cmd, loop_cmd, refine_cmd, refine_merge_cmd,
                            train_cmd, view_cmd)

# each command module exposes add_parser(subparsers) and run(args) -> int
COMMANDS = (eval_cmd, generate_cmd, train_cmd, refine_cmd, refine_merge_cmd, generator_cmd, loop_cmd, view_cmd, doctor_cmd)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="morph-warp",
        description="Make generated human motion physically plausible (the Morph method on Newton and Warp).",
    )
    parser.add_argument("--version", action="version", version=f"morph-warp {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for command in COMMANDS:
        command.add_parser(sub)
    return parser


def main(argv=None) -> int:
    """Run ``morph-warp``; returns the process exit code (2 for unusable input)."""
    from morph_warp.errors import InputError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except InputError as err:
        print(f"morph-warp {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"morph-warp {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
