"""morph-warp's own motion file: a versioned ``.npz`` holding any number of clips, read without pickle.

Schema, version 1 (every value a plain numpy array, so ``np.load(allow_pickle=False)`` reads it):

======================================  =============  =================================================
key                                     dtype, shape   meaning
======================================  =============  =================================================
``format``                              str, ()        ``"morph-warp-motion"``
``version``                             int64, ()      1
``clip_count``                          int64, ()      N
``clip_<i>/joints``                     float32,       world joint positions, Z-up metres, SMPL order,
                                        (T, J, 3)      J in {22, 24}
``clip_<i>/fps``                        float64, ()    frames per second
``clip_<i>/name``                       str, ()        clip name
``clip_<i>/condition``                  str, ()        the generator's condition ("" if none)
``clip_<i>/source_json``                str, ()        ``Motion.source`` as JSON
``clip_<i>/skeleton_names``             str, (K,)      skeleton joint names
``clip_<i>/skeleton_parents``           int64, (K,)    parent index, -1 for the root
``clip_<i>/skeleton_offsets``           float64,       rest offsets from the parent, Z-up metres
                                        (K, 3)
``clip_<i>/rotations``                  float32,       optional: local joint rotations (x, y, z, w)
                                        (T, K, 4)
``clip_<i>/root_translation``           float32,       optional (present with rotations): root
                                        (T, 3)         position, Z-up metres
======================================  =============  =================================================

``<i>`` is the clip index written with four digits (``clip_0000``). Files are written atomically
(a temporary file in the same directory, then ``os.replace``).
"""

from __future__ import annotations

import json
import contextlib
from pathlib import Path

import numpy as np

from morph_warp.errors import InputError
from morph_warp.motion.formats._common import DAMAGED_FILE_ERRORS, atomic_write, check_array, check_fps, make_motion
from morph_warp.motion.motion import Motion
from morph_warp.motion.skeleton import Skeleton, smpl_skeleton

FORMAT_TAG = "morph-warp-motion"
VERSION = 1


def _key(i: int, field: str) -> str:
    return f"clip_{i:04d}/{field}"


def _jsonable(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)


def write(path, motions: list[Motion]) -> Path:
    """Write clips to a morph-warp ``.npz`` (schema in the module docstring), atomically.

    Args:
        path: destination; its directory must exist.
        motions: one or more Motions.

    Returns:
        The written path.
    """
    if len(motions) == 0:
        raise InputError(path, "nothing to write: no motions given")
    arrays = {
        "format": np.array(FORMAT_TAG),
        "version": np.array(VERSION, dtype=np.int64),
        "clip_count": np.array(len(motions), dtype=np.int64),
    }
    for i, m in enumerate(motions):
        arrays[_key(i, "joints")] = m.joints.astype(np.float32)
        arrays[_key(i, "fps")] = np.array(m.fps, dtype=np.float64)
        arrays[_key(i, "name")] = np.array(m.name)
        arrays[_key(i, "condition")] = np.array(m.condition)
        arrays[_key(i, "source_json")] = np.array(json.dumps(m.source, default=_jsonable))
        arrays[_key(i, "skeleton_names")] = np.array(m.skeleton.names)
        arrays[_key(i, "skeleton_parents")] = np.asarray(m.skeleton.parents, dtype=np.int64)
        arrays[_key(i, "skeleton_offsets")] = np.asarray(m.skeleton.offsets, dtype=np.float64)
        if m.rotations is not None:
            arrays[_key(i, "rotations")] = m.rotations.astype(np.float32)
            arrays[_key(i, "root_translation")] = m.root_translation.astype(np.float32)
    return atomic_write(path, lambda fh: np.savez(fh, **arrays))


@contextlib.contextmanager
def open_npz(path):
    """``np.load`` of an ``.npz`` that never unpickles; InputError for pickles and damaged files.

    Keep the body to reading arrays: a ValueError raised inside it is reported as a damaged file.
    """
    try:
        loaded = np.load(path, allow_pickle=False)
        if not isinstance(loaded, np.lib.npyio.NpzFile):
            raise InputError(path, "not an .npz archive (a plain .npy array)")
        with loaded as npz:
            yield npz
    except ValueError as err:
        if "allow_pickle" in str(err):
            raise InputError(path, "file holds pickled objects; refusing to load them") from None
        raise InputError(path, f"unreadable .npz file ({err})") from None
    except DAMAGED_FILE_ERRORS as err:
        raise InputError(path, f"unreadable or truncated .npz file ({err})") from None


def load_npz_arrays(path) -> dict:
    """All arrays of an ``.npz`` (see :func:`open_npz`)."""
    with open_npz(path) as npz:
        return {k: npz[k] for k in npz.files}


def read(path, fps: float | None = None) -> list[Motion]:
    """Read every clip of a morph-warp ``.npz``.

    Args:
        path: the file.
        fps: overrides the stored frame rate of every clip (it does not resample).

    Returns:
        The clips, as written (``source`` gains path/format/fps_in; the stored source is kept under
        ``source["stored"]``).
    """
    arrays = load_npz_arrays(path)
    if str(arrays.get("format", "")) != FORMAT_TAG:
        raise InputError(path, f"not a {FORMAT_TAG} file")
    version = _int(path, arrays, "version")
    if version != VERSION:
        raise InputError(
            path, f"{FORMAT_TAG} version {version} is not supported (this morph-warp reads version {VERSION})"
        )
    count = _int(path, arrays, "clip_count")
    if count < 1:
        raise InputError(path, "file holds no clips")
    return [_read_clip(path, arrays, i, fps) for i in range(count)]


def _int(path, arrays: dict, key: str) -> int:
    a = arrays.get(key)
    if a is None or a.shape != () or a.dtype.kind not in "iu":
        raise InputError(path, f"'{key}' must be an integer")
    return int(a)


def _get(path, arrays: dict, i: int, field: str) -> np.ndarray:
    key = _key(i, field)
    if key not in arrays:
        raise InputError(path, f"missing array '{key}'")
    return arrays[key]


def _str(path, arrays: dict, i: int, field: str) -> str:
    a = _get(path, arrays, i, field)
    if a.shape != () or a.dtype.kind != "U":
        raise InputError(path, f"'{_key(i, field)}' must be a string")
    return str(a)


def _skeleton(path, arrays: dict, i: int) -> Skeleton:
    names = _get(path, arrays, i, "skeleton_names")
    parents = _get(path, arrays, i, "skeleton_parents")
    offsets = _get(path, arrays, i, "skeleton_offsets")
    k = names.shape[0] if names.ndim == 1 else -1
    if names.dtype.kind != "U" or parents.shape != (k,) or parents.dtype.kind not in "iu" or offsets.shape != (k, 3):
        raise InputError(path, f"clip {i}: malformed skeleton arrays")
    if k < 1 or np.any(parents >= np.arange(k)) or parents[0] != -1 or not np.all(np.isfinite(offsets)):
        raise InputError(path, f"clip {i}: skeleton parents must precede their children, root first")
    sk = smpl_skeleton()
    names_t = tuple(str(n) for n in names)
    if names_t == sk.names and np.array_equal(parents, sk.parents) and np.array_equal(offsets, sk.offsets):
        return sk
    offsets = offsets.astype(np.float64)
    parents = parents.astype(np.int64)
    offsets.setflags(write=False)
    parents.setflags(write=False)
    return Skeleton(names_t, parents, offsets)


def _read_clip(path, arrays: dict, i: int, fps) -> Motion:
    stored_fps = _get(path, arrays, i, "fps")
    if stored_fps.shape != () or stored_fps.dtype.kind not in "fiu":
        raise InputError(path, f"'{_key(i, 'fps')}' must be a number")
    stored_fps = float(stored_fps)
    rate = check_fps(path, stored_fps if fps is None else fps)
    joints = check_array(path, _get(path, arrays, i, "joints"), f"clip {i} joints", (None, (22, 24), 3))
    skeleton = _skeleton(path, arrays, i)
    rotations = root = None
    if _key(i, "rotations") in arrays:
        t = joints.shape[0]
        rotations = check_array(path, arrays[_key(i, "rotations")], f"clip {i} rotations", (t, skeleton.joint_count, 4))
        root = check_array(path, _get(path, arrays, i, "root_translation"), f"clip {i} root_translation", (t, 3))
    try:
        stored_source = json.loads(_str(path, arrays, i, "source_json"))
    except json.JSONDecodeError:
        raise InputError(path, f"clip {i}: source_json is not valid JSON") from None
    source = {"path": str(path), "format": "ours", "fps_in": rate, "stored": stored_source}
    return make_motion(
        path,
        joints=joints,
        fps=rate,
        rotations=rotations,
        root_translation=root,
        skeleton=skeleton,
        condition=_str(path, arrays, i, "condition"),
        name=_str(path, arrays, i, "name"),
        source=source,
    )
