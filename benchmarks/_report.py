"""Shared helpers of the benchmark scripts: where and with what a benchmark ran, a JSON record of it in
``benchmarks/results/<name>.json``, and a plain-text table for the terminal."""

from __future__ import annotations

import json
import platform
import shlex
import subprocess
import sys
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"
PACKAGES = ("warp-lang", "newton", "torch", "numpy")


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _git(args: list[str], cwd: Path) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout if out.returncode == 0 else None


def git_state(cwd: Path = Path(__file__).resolve().parent, listed: int = 20) -> dict:
    """``git_commit``: HEAD of the repository holding ``cwd`` (None outside one); ``git_modified``: the tracked files
    that differ from it (at most ``listed`` names, then "... and N more"). A copy of the tree whose repository metadata
    lags the files (as on the GPU machine, whose copy keeps the session's first HEAD) shows as a list here."""
    head = (_git(["rev-parse", "HEAD"], cwd) or "").strip() or None
    status = _git(["status", "--porcelain", "--untracked-files=no"], cwd) if head else None
    modified = sorted(line[3:].strip() for line in (status or "").splitlines() if line.strip())
    if len(modified) > listed:
        modified = modified[:listed] + [f"... and {len(modified) - listed} more"]
    return {"git_commit": head, "git_modified": modified}


def card_name(device: str) -> str:
    """The accelerator a torch device string names: ``torch.cuda.get_device_name`` for "cuda[:i]", else "cpu"."""
    if device.startswith("cuda"):
        import torch

        return torch.cuda.get_device_name(torch.device(device))
    return "cpu"


def environment(device: str) -> dict:
    """Card, CPU, package versions, Python, command line, UTC date, git commit and modified files of this run."""
    return {
        "card": card_name(device),
        "cpu": _cpu_model(),
        "versions": {name: _version(name) for name in PACKAGES},
        "python": platform.python_version(),
        "command": shlex.join(["python", *sys.argv]),
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        **git_state(),
    }


def write_result(name: str, payload: dict, directory: Path = RESULTS) -> Path:
    """Write ``payload`` as indented JSON to ``<directory>/<name>.json``; returns the path."""
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"{name}.json"
    path.write_text(json.dumps(payload, indent=2) + "\n")
    return path


def format_table(header: list[str], rows: list[list]) -> str:
    """Columns right-aligned to their widest cell; floats with 3 significant decimals."""
    def cell(x):
        return f"{x:.3f}" if isinstance(x, float) else str(x)

    cells = [[cell(x) for x in row] for row in [header, *rows]]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def print_table(header: list[str], rows: list[list]) -> None:
    print(format_table(header, rows))


def named_path(value: str) -> tuple[str, Path]:
    """argparse type of a ``NAME=PATH`` argument -> (name, Path)."""
    import argparse

    name, sep, path = value.partition("=")
    if not sep or not name or not path:
        raise argparse.ArgumentTypeError(f"expected NAME=PATH, got {value!r}")
    return name, Path(path)


def named_paths(value: str) -> tuple[str, list[str]]:
    """argparse type of a ``NAME=PATH[,PATH...]`` argument -> (name, [path, ...]) (empty items dropped)."""
    import argparse

    name, sep, joined = value.partition("=")
    paths = [p for p in joined.split(",") if p]
    if not sep or not name or not paths:
        raise argparse.ArgumentTypeError(f"expected NAME=PATH[,PATH...], got {value!r}")
    return name, paths


def add_set_argument(ap) -> None:
    """The repeatable ``--set NAME=PATH[,PATH...]`` flag of the benchmarks that compare named sets of motion files
    or directories; ``args.set`` is a list of (name, [path, ...])."""
    ap.add_argument("--set", action="append", required=True, type=named_paths, metavar="NAME=PATH[,PATH...]",
                    help="a named set of motion files or directories (repeatable)")


def add_rollout_arguments(ap) -> None:
    """The flags of the benchmarks that simulate clips from frame 0 with a trained policy (as refine does):
    --checkpoint, --motions, --device, --batch."""
    ap.add_argument("--checkpoint", required=True, help="policy checkpoint (training checkpoint or exported policy)")
    ap.add_argument("--motions", nargs="+", required=True, help="motion files or directories")
    ap.add_argument("--device", default="cpu", help="simulation and policy device (default cpu)")
    ap.add_argument("--batch", type=int, default=64, help="parallel worlds (default 64)")


def simulate_from_args(args, wrap_policy=None, expand_motions=None, record: bool = False):
    """Simulate the clips of ``--motions`` from frame 0 with the policy of ``--checkpoint`` (the flags of
    :func:`add_rollout_arguments`), as refine does.

    Args:
        wrap_policy: optional ``fn(policy) -> policy`` applied to the loaded policy (e.g. zero actions).
        expand_motions: optional ``fn(motions) -> motions`` applied to the loaded clips (e.g. later starts).
        record: keep every step's reward terms (``SimulatedClip.terms``).

    Returns:
        (policy, reference ``ReferenceClips``, list of ``SimulatedClip`` in clip order).
    """
    import warp as wp

    from morph_warp.cli.common import expand_inputs
    from morph_warp.pipeline.policy import load_policy
    from morph_warp.pipeline.refine import simulate
    from morph_warp.pipeline.train import load_motions
    from morph_warp.sim.reference import build_reference

    wp.config.log_level = wp.LOG_WARNING
    policy = load_policy(args.checkpoint, device=args.device)
    if wrap_policy is not None:
        policy = wrap_policy(policy)
    motions = load_motions([str(p) for p in expand_inputs(args.motions)], max_tilt_deg=policy.max_tilt_deg)
    if expand_motions is not None:
        motions = expand_motions(motions)
    reference = build_reference(motions, policy.env_config.control_hz)
    sims, _ = simulate(reference, policy, device=args.device, batch=args.batch, seed=0, record=record)
    return policy, reference, sims
