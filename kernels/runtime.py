"""Warp start-up, device selection and argument checks shared by the kernel launchers."""

from __future__ import annotations

import numpy as np
import warp as wp

_started = False


def init_warp() -> None:
    """Initialise Warp once, without its start-up banner and module-load messages.

    If the log level is still Warp's default (info), it is raised to warnings first; a level the
    caller set is left alone. Calling this again does nothing.
    """
    global _started
    if _started:
        return
    if wp.config.log_level == wp.LOG_INFO:
        wp.config.log_level = wp.LOG_WARNING
    wp.init()
    _started = True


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
    try:
        return wp.get_device(device)
    except (ValueError, RuntimeError) as exc:
        names = ", ".join(str(d) for d in wp.get_devices())
        raise ValueError(f"unknown Warp device {device!r}; this machine has: {names}") from exc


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
