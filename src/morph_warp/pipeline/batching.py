"""Out-of-memory fallback: halve the number of parallel worlds and try again instead of crashing.

:func:`shrink_on_oom` runs ``attempt(n)`` (build the env of n worlds and simulate everything) and,
when it raises an out-of-memory error (:func:`is_out_of_memory`), frees what the failed attempt
held and runs ``attempt(n // 2)``, down to one world; other errors, and an OOM at one world, are
raised as they are. Every attempt starts from scratch, so the result is the one a run with the
final world count gives (refine: the same as ``--batch n``).
"""

from __future__ import annotations

import gc
import sys

# messages of allocation failures that are not exception types of their own
_OOM_MESSAGES = (
    "out of memory",  # CUDA runtime / driver ("CUDA error: out of memory", "CUDA out of memory")
    "cuda_error_out_of_memory",
    "cudaerrormemoryallocation",
    "failed to allocate",  # Warp's allocators (host and device)
    "can't allocate memory",  # torch's CPU allocator
    "cannot allocate memory",  # ENOMEM
)
# allocation failures that fewer worlds do not fix (Warp: allocating inside a CUDA graph capture without a mempool)
_NOT_OOM_MESSAGES = ("memory pools are not",)


def is_out_of_memory(err: BaseException) -> bool:
    """Whether ``err`` (or an exception it was raised from or during) is a host or device allocation failure.

    Recognises ``MemoryError`` (numpy's too), ``torch.OutOfMemoryError`` (= ``torch.cuda.OutOfMemoryError``),
    and the messages of CUDA, Warp and torch's CPU allocator (``RuntimeError``).
    """
    seen = set()
    e = err
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if isinstance(e, MemoryError) or any(cls.__name__ == "OutOfMemoryError" for cls in type(e).__mro__):
            return True
        text = str(e).lower()
        if isinstance(e, RuntimeError) and any(m in text for m in _OOM_MESSAGES) and not any(m in text for m in _NOT_OOM_MESSAGES):
            return True
        e = e.__cause__ or e.__context__
    return False


def _first_line(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    return f"{type(err).__name__}: {text[0][:160]}" if text else type(err).__name__


def release_memory() -> None:
    """Collect garbage (the failed attempt's env and buffers) and return torch's cached CUDA blocks."""
    gc.collect()
    torch = sys.modules.get("torch")
    if torch is not None and torch.cuda.is_available() and torch.cuda.is_initialized():
        torch.cuda.empty_cache()


def warn_stderr(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def shrink_on_oom(attempt, worlds: int, warn=warn_stderr, what: str = "worlds"):
    """``attempt(n)`` for n = worlds, worlds // 2, ..., 1 until one does not run out of memory.

    Args:
        attempt: ``fn(n) -> result``; must not keep state between calls (each call starts over).
        worlds: the first n (>= 1).
        warn: told one line per retry, e.g. ``"out of memory with 1024 worlds (...); retrying with 512"``.
        what: the noun of n in the warning.

    Returns:
        (result, n) of the first attempt that succeeded.

    Raises:
        The attempt's error when it is not an OOM, or when it runs out of memory with n = 1.
    """
    n = max(1, int(worlds))
    while True:
        try:
            return attempt(n), n
        except Exception as err:  # noqa: BLE001 (re-raised unless it is an OOM that fewer worlds may fix)
            if n <= 1 or not is_out_of_memory(err):
                raise
            message = _first_line(err)
        release_memory()  # outside the except block: the traceback (and the failed env) is gone by now
        smaller = max(1, n // 2)
        warn(f"warning: out of memory with {n} {what} ({message}); retrying with {smaller}")
        n = smaller
