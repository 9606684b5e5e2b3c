"""Entry point of ``morph-warp``: parses the subcommand and turns bad input into exit code 2."""

from __future__ import annotations

import argparse
import os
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


def run(argv=None) -> None:
    """The console entry point: :func:`main`, then exit with its code.

    Once Warp is loaded, the process leaves with ``os._exit`` after flushing Python's and C's stdio: the
    interpreter's teardown of the loaded Warp modules took 2.4 s of a 10.6 s ``morph-warp refine`` of the
    bundled sample on CPU, after the last line was printed. Every output is complete by then (files are
    written to a temporary name and renamed, rerun recordings are flushed and disconnected, worker pools
    and process groups are shut down before ``main`` returns). The normal exit is kept under a profiler or
    tracer (cProfile, coverage write their files at exit), with ``MORPH_WARP_FULL_EXIT=1``, and when
    ``main`` raises.
    """
    code = main(argv)
    fast = ("warp" in sys.modules and sys.getprofile() is None and sys.gettrace() is None
            and os.environ.get("MORPH_WARP_FULL_EXIT", "") in ("", "0"))
    if fast:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):  # a closed pipe: nothing more can be written anyway
                pass
        try:
            import ctypes

            ctypes.CDLL(None).fflush(None)  # what native code printed into C's buffers
        except (OSError, AttributeError):
            pass
        os._exit(code)
    raise SystemExit(code)


if __name__ == "__main__":
    run()
