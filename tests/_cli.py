"""Run ``morph-warp`` in-process for tests: exit code and captured output."""

import contextlib
import io

from morph_warp.cli.main import main


def run_cli(*argv) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of ``morph-warp *argv``."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(argv))
    return code, out.getvalue(), err.getvalue()
