"""Sharded refinement: which clips a shard refines, where it writes, and merging the shards.

A large dataset is refined by n independent processes (``morph-warp refine --shard i/n``, or one
per GPU under ``torchrun``, where the env vars ``RANK`` / ``WORLD_SIZE`` give the shard), then
``morph-warp refine-merge SHARD... OUT`` joins their files into one refine output.

Assignment (deterministic, by global clip index): the global clip list is every clip of the
expanded inputs in the order ``refine`` reads them (``cli.common.expand_inputs``: files as given,
directories sorted). It is cut into blocks of B = ``--batch`` clips, exactly the batches an
unsharded run simulates; block b (clips bB .. bB+B-1) belongs to shard b mod n. Each shard
simulates the same worlds with the same env size (``min(B, total clips)``) as the unsharded run,
so on the CPU the merged file has the same arrays as an unsharded run with the same inputs,
checkpoint, ``--batch``, ``--seed`` and device (``tests/test_refine_shards.py``), up to the ``--retries``
tries (``pipeline.retry``): those of a shard move each clip as the unsharded run does (drawn per global clip index)
but run in batches of the shard's own rejected clips (sequential: the first pass is the unsharded run's) or of its
own placements (parallel: its first placements too), so a borderline clip can be decided otherwise by rounding. With fewer than
n*B clips some shards hold no clips; they still write a (clip-less) shard file so the merge can
check that every shard ran.

Shard files: ``OUT.npz`` -> ``OUT.shard-<i>-of-<n>.npz`` (:func:`shard_path`), the
``motion.formats.refined`` schema (version 1) with ``meta_json["shard"]`` =
``{"index": i, "count": n, "clips": N, "clip_indices": [global index of each stored clip],
"inputs_sha256": digest of every input clip}``; a clip-less shard has ``clip_count`` 0 and only the
header arrays. Each is written atomically, so a crashed shard leaves no file and is rerun alone.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from pathlib import Path

import numpy as np

from morph_warp.errors import InputError

SHARD_KEY = "shard"
# metadata that may differ between shards of one run (the rest must agree)
PER_SHARD_META = ("shard", "ifr", "device")
_SHARD_RE = re.compile(r"^\s*(\d+)\s*/\s*(\d+)\s*$")


def parse_shard(text: str) -> tuple[int, int]:
    """``"i/n"`` -> (i, n) with 0 <= i < n. InputError (``--shard``) otherwise."""
    match = _SHARD_RE.match(str(text))
    if match:
        i, n = int(match.group(1)), int(match.group(2))
        if 0 <= i < n:
            return i, n
    raise InputError("--shard", f"must be I/N with 0 <= I < N (e.g. 0/4), got {text!r}")


def shard_from_env(environ=None) -> tuple[int, int] | None:
    """The shard torchrun implies: (RANK, WORLD_SIZE) when both are set, else None.

    Raises:
        InputError: RANK / WORLD_SIZE are not integers with 0 <= RANK < WORLD_SIZE.
    """
    env = os.environ if environ is None else environ
    if "RANK" not in env or "WORLD_SIZE" not in env:
        return None
    return parse_shard(f"{env['RANK']}/{env['WORLD_SIZE']}")


def local_device(device: str, environ=None) -> str:
    """Under torchrun, a bare ``"cuda"`` becomes ``"cuda:<LOCAL_RANK>"`` (one GPU per process)."""
    env = os.environ if environ is None else environ
    if str(device) == "cuda" and str(env.get("LOCAL_RANK", "")).isdigit():
        return f"cuda:{int(env['LOCAL_RANK'])}"
    return str(device)


def shard_indices(clip_count: int, index: int, count: int, batch: int) -> list[int]:
    """Global indices (ascending) of the clips of shard ``index`` of ``count``: blocks of ``batch``
    consecutive clips, block b to shard b mod count."""
    if not (0 <= index < count) or batch < 1:
        raise ValueError(f"bad shard {index}/{count} or batch {batch}")
    return [k for k in range(int(clip_count)) if (k // int(batch)) % int(count) == index]


def shard_path(path, index: int, count: int, directory: bool = False) -> Path:
    """Where shard ``index`` of ``count`` writes ``path``: a file ``a/out.npz`` -> ``a/out.shard-0-of-2.npz``;
    a ``directory`` ``DIR`` -> ``DIR/shard-0-of-2``."""
    p = Path(path)
    if directory:
        return p / f"shard-{index}-of-{count}"
    return p.with_name(f"{p.stem}.shard-{index}-of-{count}{p.suffix}")


def inputs_digest(motions) -> str:
    """SHA-256 (hex) of every clip's name, frame rate, and joint array (float32 bytes), in order:
    shards of one run must have read the same inputs."""
    h = hashlib.sha256()
    for m in motions:
        h.update(json.dumps([str(m.name), float(m.fps), list(np.shape(m.joints))]).encode())
        h.update(np.ascontiguousarray(m.joints, np.float32).tobytes())
    return h.hexdigest()


def shard_record(index: int, count: int, clip_count: int, indices, digest: str) -> dict:
    """The ``meta_json["shard"]`` object of a shard file (see the module docstring)."""
    return {"index": int(index), "count": int(count), "clips": int(clip_count), "clip_indices": [int(k) for k in indices],
            "inputs_sha256": str(digest)}


def write_empty_shard(path, meta: dict, up_axis: str = "Z") -> Path:
    """Write a clip-less shard file (header arrays of the refined schema, ``clip_count`` 0), atomically."""
    from morph_warp.motion.formats import refined
    from morph_warp.motion.formats._common import atomic_write

    arrays = {"format": np.array(refined.FORMAT_TAG), "version": np.array(refined.VERSION, np.int64),
              "up_axis": np.array(up_axis), "clip_count": np.array(0, np.int64),
              "meta_json": np.array(json.dumps(refined.json_safe(meta), allow_nan=False))}
    return atomic_write(path, lambda fh: np.savez(fh, **arrays))


# ------------------------------------------------------------------------------------------------ merge


def _read_shard(path) -> tuple[dict, dict]:
    """(raw arrays, meta) of a shard file; InputError unless it is a valid refined file with a shard record."""
    from morph_warp.motion.formats import refined
    from morph_warp.motion.formats.ours import load_npz_arrays

    if not Path(path).is_file():
        raise InputError(path, "no such file")
    arrays = load_npz_arrays(path)
    if str(arrays.get("format", "")) != refined.FORMAT_TAG:
        raise InputError(path, f"not a {refined.FORMAT_TAG} file")
    try:
        meta = json.loads(str(arrays["meta_json"]))
        count = int(arrays["clip_count"])
    except (KeyError, ValueError, TypeError):
        raise InputError(path, "malformed header (meta_json, clip_count)") from None
    record = meta.get(SHARD_KEY) if isinstance(meta, dict) else None
    keys = ("index", "count", "clips", "clip_indices", "inputs_sha256")
    if not isinstance(record, dict) or any(k not in record for k in keys):
        raise InputError(path, "not a shard file (no shard record in its metadata; written by refine --shard)")
    if len(record["clip_indices"]) != count:
        raise InputError(path, f"holds {count} clips but its shard record lists {len(record['clip_indices'])}")
    if count:
        refined.read_refined(path)  # full schema check of every clip
    return arrays, meta


def _settings(meta: dict) -> dict:
    return {k: v for k, v in meta.items() if k not in PER_SHARD_META}


def merge_shards(shard_paths, out) -> tuple[Path, int]:
    """Check that ``shard_paths`` are one complete sharded run and write the unsharded refine output.

    Checks: every file is a shard file; all have the same shard count n and every index 0..n-1 is
    present exactly once; the same total clip count, inputs digest, up axis, format version and run
    settings (tau, checkpoint, seed, batch... everything in the metadata but the shard record, IFR
    and device); together they hold every global clip index exactly once. Clips are written in
    global order with the arrays of the shard files unchanged (``clip_<global index>/...``); the
    metadata is the shards' settings with the IFR over all clips and the device (the common one,
    else the shards' devices joined by ","), as an unsharded run writes it. Atomic.

    Returns:
        (the written path, the clip count).

    Raises:
        InputError: any check fails (one line naming the file or the shard).
    """
    from morph_warp.motion.formats._common import atomic_write

    paths = [Path(p) for p in shard_paths]
    out = Path(out)
    if out.suffix.lower() != ".npz":
        raise InputError(out, "OUT must be a .npz file")
    if not paths:
        raise InputError(None, "no shard files given")
    if any(out.resolve() == p.resolve() for p in paths):
        raise InputError(out, "OUT is one of the shard files")
    shards = [(p, *_read_shard(p)) for p in paths]
    first_path, first_arrays, first_meta = shards[0]
    n = int(first_meta[SHARD_KEY]["count"])
    by_index: dict[int, Path] = {}
    for path, arrays, meta in shards:
        rec = meta[SHARD_KEY]
        if int(rec["count"]) != n:
            raise InputError(path, f"is shard {rec['index']} of {rec['count']}, but {first_path} is of {n}")
        i = int(rec["index"])
        if i in by_index:
            raise InputError(path, f"shard {i} of {n} is given twice (also {by_index[i]})")
        by_index[i] = path
        for what, a, b in (("total clip count", rec["clips"], first_meta[SHARD_KEY]["clips"]),
                           ("inputs", rec["inputs_sha256"], first_meta[SHARD_KEY]["inputs_sha256"]),
                           ("up axis", str(arrays["up_axis"]), str(first_arrays["up_axis"])),
                           ("format version", int(arrays["version"]), int(first_arrays["version"]))):
            if a != b:
                raise InputError(path, f"its {what} differs from {first_path}'s: shards of different runs")
        s, s0 = _settings(meta), _settings(first_meta)
        for key in sorted(set(s) | set(s0)):
            if s.get(key) != s0.get(key):
                raise InputError(path, f"its {key} ({s.get(key)!r}) differs from {first_path}'s ({s0.get(key)!r})")
    missing = [i for i in range(n) if i not in by_index]
    if missing:
        raise InputError(None, f"shard{'s' if len(missing) > 1 else ''} {', '.join(map(str, missing))} of {n} "
                               f"missing (rerun refine --shard {missing[0]}/{n})")
    total = int(first_meta[SHARD_KEY]["clips"])
    owner: dict[int, tuple] = {}
    for path, arrays, meta in shards:
        for local, k in enumerate(meta[SHARD_KEY]["clip_indices"]):
            if not (0 <= int(k) < total) or int(k) in owner:
                raise InputError(path, f"global clip index {k} is out of range or stored twice")
            owner[int(k)] = (arrays, local)
    if len(owner) != total:
        raise InputError(None, f"the shards hold {len(owner)} of {total} clips")

    merged = {key: first_arrays[key] for key in ("format", "version", "up_axis")}
    merged["clip_count"] = np.array(total, np.int64)
    accepted = 0
    for k in range(total):
        arrays, local = owner[k]
        prefix = f"clip_{local:04d}/"
        for key, value in arrays.items():
            if key.startswith(prefix):
                merged[f"clip_{k:04d}/{key[len(prefix):]}"] = value
        accepted += bool(arrays[prefix + "accepted"])
    devices = sorted({str(meta.get("device")) for _, _, meta in shards})
    meta = {key: value for key, value in first_meta.items() if key != SHARD_KEY}
    meta["ifr"] = (total - accepted) / total
    if "device" in meta:
        meta["device"] = devices[0] if len(devices) == 1 else ",".join(devices)
    merged["meta_json"] = np.array(json.dumps(meta, allow_nan=False))
    return atomic_write(out, lambda fh: np.savez(fh, **merged)), total
