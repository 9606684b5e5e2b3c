"""Checks of a ``--device`` flag, each an InputError (exit 2, one line) naming it; the imports are inside, so that a
command that needs only Warp or only torch loads only that one."""

from __future__ import annotations

from morph_warp.errors import InputError


def check_warp_device(device: str) -> None:
    """Refuse a device Warp cannot use; the message names the devices this machine has."""
    from morph_warp.kernels.runtime import warp_device

    try:
        warp_device(device)
    except ValueError as err:
        raise InputError("--device", str(err).split("\n")[0]) from None


def check_torch_device(device: str) -> None:
    """Refuse a device torch cannot use (a name it does not know, or CUDA in a build without it)."""
    import torch

    try:
        dev = torch.device(device)
    except (RuntimeError, ValueError) as err:
        raise InputError("--device", str(err).split("\n")[0]) from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise InputError("--device", "this torch build has no CUDA")


def check_device(device: str) -> None:
    """Refuse a device that Warp or torch cannot use. Warp first: its message names this machine's devices, torch's
    lists every device type it knows."""
    check_warp_device(device)
    check_torch_device(device)
