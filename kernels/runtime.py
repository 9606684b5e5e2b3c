"""Warp start-up, device selection and argument checks shared by the kernel launchers."""

from __future__ import annotations

import os
import sys
import tempfile

import numpy as np
import warp as wp

_started = False

NO_CUDA_DRIVER_LINE = b"Warp CUDA warning: Could not find or load the NVIDIA CUDA driver."
"""Start of the line Warp's native library writes to stderr (not through Python's logging) when it starts on a
machine without an NVIDIA driver: on every CPU-only run, and once more in every worker process. ``init_warp`` drops
it; ``warp_device`` says so when a CUDA device is asked for there, and ``morph-warp doctor`` lists the devices."""


def init_warp() -> None:
    """Initialise Warp once, without its start-up banner, module-load messages and no-driver warning.

    If the log level is still Warp's default (info), it is raised to warnings first; a level the
    caller set is left alone. Calling this again does nothing.
    """
    global _started
    if _started:
        return
    if wp.config.log_level == wp.LOG_INFO:
        wp.config.log_level = wp.LOG_WARNING
    call_dropping_stderr_lines(wp.init, NO_CUDA_DRIVER_LINE)
    _started = True


def call_dropping_stderr_lines(fn, prefix: bytes):
    """``fn()`` with file descriptor 2 captured, then everything it wrote there written back except the lines
    that start with ``prefix``. Works for native code (C ``fprintf(stderr)``), which Python's ``sys.stderr``
    never sees. Where descriptor 2 cannot be duplicated (closed), ``fn`` runs as is. Returns ``fn()``'s value."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):
        return fn()
    with tempfile.TemporaryFile() as captured:
        os.dup2(captured.fileno(), 2)
        try:
            return fn()
        finally:
            try:
                sys.stderr.flush()
            except (OSError, ValueError, AttributeError):
                pass
            os.dup2(saved, 2)
            os.close(saved)
            captured.seek(0)
            kept = b"".join(line for line in captured.read().splitlines(keepends=True) if not line.startswith(prefix))
            if kept:
                os.write(2, kept)


def warp_device(device=None) -> wp.Device:
    """The Warp device named by ``device``.

    Args:
        device: ``"cpu"``, ``"cuda"``, ``"cuda:N"``, a ``wp.Device``, or None for Warp's
            default device (``cuda:0`` when a GPU is present, else ``cpu``).

    Raises:
        ValueError: if no such device exists on this machine.
    """
    init_warp()
    if isinstance(device, wp.Device):
        return device
    # without a CUDA device, Warp's own lookup of a "cuda" name prints native CUDA errors before it fails
    if isinstance(device, str) and device.startswith("cuda") and wp.get_cuda_device_count() == 0:
        raise ValueError(_unknown_device(device))
    try:
        return wp.get_device(device)
    except (ValueError, RuntimeError) as exc:
        raise ValueError(_unknown_device(device)) from exc


def cuda_driver_found() -> bool:
    """Whether Warp found an NVIDIA driver (it may still have no CUDA device). Call after Warp has started
    (``init_warp``; ``morph-warp doctor`` starts it with its own log level)."""
    return wp.get_cuda_driver_version() is not None


def _unknown_device(device) -> str:
    names = ", ".join(str(d) for d in wp.get_devices())
    why = "" if cuda_driver_found() else " (Warp found no CUDA driver)"
    return f"unknown Warp device {device!r}; this machine has: {names}{why}"


def float_array(name: str, value, shape_tail: tuple, ndim: int) -> np.ndarray:
    """``value`` as a C-contiguous float32 numpy array, checked for launchers.

    Args:
        name: the argument's name, for error messages.
        value: array-like of real numbers.
        shape_tail: required sizes of the trailing axes (e.g. ``(3,)``).
        ndim: required number of axes.

    Raises:
        ValueError: if the array is not real-valued, has the wrong shape, or holds NaN/inf.
    """
    arr = np.asarray(value)
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise ValueError(f"{name} must hold real numbers, got dtype {arr.dtype}")
    tail = tuple(arr.shape[arr.ndim - len(shape_tail):]) if arr.ndim >= len(shape_tail) else ()
    if arr.ndim != ndim or tail != tuple(shape_tail):
        want = ", ".join(["*"] * (ndim - len(shape_tail)) + [str(s) for s in shape_tail])
        raise ValueError(f"{name} must have shape ({want}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return np.ascontiguousarray(arr, dtype=np.float32)


def check_warp_array(name: str, value, dtype, ndim: int) -> None:
    """Raise ValueError unless ``value`` is a ``wp.array`` of ``dtype`` with ``ndim`` axes."""
    if not isinstance(value, wp.array):
        raise ValueError(f"{name} must be a wp.array, got {type(value).__name__}")
    if value.dtype != dtype or value.ndim != ndim:
        raise ValueError(
            f"{name} must be a {ndim}-d wp.array of {dtype.__name__}, got {value.ndim}-d of {value.dtype.__name__}"
        )
