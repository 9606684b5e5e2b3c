"""Compile the Warp modules of the env's step in parallel before their first launch.

Warp compiles a module the first time one of its kernels launches, one module after another, so a cold
kernel cache (a new machine, a new Newton or Warp version) costs the sum of every module's compile time in
the first step. :func:`preload` hands the modules that already exist at import time to ``wp.force_load``
with worker threads: their Python code generation still runs one at a time (Warp holds a lock for it), the
C++/CUDA compiles overlap. With a warm cache each load is a hash check and a file load.

``STEP_MODULES`` lists the Python modules whose Warp code the env's build and step launch (a training
iteration on CPU, Newton 1.8 / MuJoCo Warp of this pin; regenerate with ``scripts/list_step_modules.py``).
Kernels that MuJoCo Warp makes per model at run time (module ``unique``) are not among them: they do not
exist before the model does and still compile on first launch.
"""

from __future__ import annotations

import importlib
import os
import time

import warp as wp

STEP_MODULES = (
    "newton._src.sim.articulation",
    "newton._src.solvers.mujoco.kernels",
    "newton._src.geometry.bvh",
    "mujoco_warp._src.constraint",
    "mujoco_warp._src.derivative",
    "mujoco_warp._src.forward",
    "mujoco_warp._src.passive",
    "mujoco_warp._src.set_const",
    "mujoco_warp._src.smooth",
    "mujoco_warp._src.solver",
    "mujoco_warp._src.support",
    "morph_warp.kernels.contact_slip",
    "morph_warp.kernels.env_ops",
    "morph_warp.kernels.imitation",
    "morph_warp.kernels.sampling",
    "morph_warp.kernels.shape_height",
)

MAX_WORKERS = 8
WORKERS_VARIABLE = "MORPH_WARP_COMPILE_WORKERS"


def default_workers() -> int:
    """Threads for :func:`preload`: the environment variable ``MORPH_WARP_COMPILE_WORKERS`` where set (0: no
    preload, every module compiles on its first launch), else the CPUs this process may use, at most
    ``MAX_WORKERS``."""
    given = os.environ.get(WORKERS_VARIABLE, "").strip()
    if given:
        try:
            value = int(given)
        except ValueError:
            raise ValueError(f"{WORKERS_VARIABLE} must be a whole number >= 0, got {given!r}") from None
        if value < 0:
            raise ValueError(f"{WORKERS_VARIABLE} must be a whole number >= 0, got {given!r}")
        return value
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cpus = os.cpu_count() or 1
    return max(1, min(cpus, MAX_WORKERS))


def step_modules(names=STEP_MODULES) -> list:
    """The Warp ``Module`` objects of ``names`` (Python module names) that are importable and hold Warp code;
    the others are skipped (a renamed module of another Newton version then compiles on first launch)."""
    found = []
    for name in names:
        try:
            importlib.import_module(name)
        except ImportError:
            continue
        module = wp.get_module(name)
        if module.kernels or module.functions or module.structs:
            found.append(module)
    return found


def preload(device, names=STEP_MODULES, workers: int | None = None) -> float:
    """Load (compiling where the kernel cache lacks them) the Warp modules of ``names`` on ``device``,
    ``workers`` threads at a time (default :func:`default_workers`; 0: nothing is loaded here). Returns seconds."""
    started = time.perf_counter()
    workers = default_workers() if workers is None else int(workers)
    modules = step_modules(names) if workers > 0 else []
    if modules:
        wp.force_load(device=device, modules=modules, max_workers=workers)
    return time.perf_counter() - started
