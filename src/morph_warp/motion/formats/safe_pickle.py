"""Reading pickled ``.npy`` files (MDM's ``results.npy``) without ever executing pickled code.

``np.save`` of a dict writes a 0-d object array whose payload is a pickle. Unpickling untrusted
data with the standard loader can call any importable function (``os.system`` included), so this
module parses the ``.npy`` header with ``numpy.lib.format`` and unpickles the payload with a
restricted ``pickle.Unpickler`` whose ``find_class`` resolves only the few globals that numpy
arrays, dtypes and scalars need. Dicts, lists, tuples, strings, bytes and numbers are built by
pickle opcodes directly and need no globals. Anything else is refused with an ``InputError``.
"""

from __future__ import annotations

import io
import pickle

import numpy as np
from numpy.lib import format as npformat

from morph_warp.errors import InputError
from morph_warp.motion.formats._common import DAMAGED_FILE_ERRORS

# (module, name) pairs a numpy-array pickle may reference; numpy 1.x writes numpy.core.*,
# numpy 2.x writes numpy._core.*; both resolve to the same objects.
_MULTIARRAY_NAMES = ("_reconstruct", "scalar")
ALLOWED_GLOBALS = frozenset(
    {(mod, name) for mod in ("numpy.core.multiarray", "numpy._core.multiarray") for name in _MULTIARRAY_NAMES}
    | {("numpy", "ndarray"), ("numpy", "dtype")}
)


def _multiarray():
    try:
        from numpy._core import multiarray  # numpy >= 2
    except ImportError:  # numpy 1.x
        from numpy.core import multiarray
    return multiarray


class UnsafePickleError(pickle.UnpicklingError):
    """The pickle references a global outside ``ALLOWED_GLOBALS``."""


class RestrictedUnpickler(pickle.Unpickler):
    """A ``pickle.Unpickler`` that resolves only ``ALLOWED_GLOBALS`` and has no persistent ids."""

    def find_class(self, module: str, name: str):
        if (module, name) not in ALLOWED_GLOBALS:
            raise UnsafePickleError(
                f"refusing to unpickle {module}.{name}: "
                "only numpy arrays, dicts, lists, strings and numbers are allowed"
            )
        if module == "numpy":
            return getattr(np, name)
        return getattr(_multiarray(), name)

    def persistent_load(self, pid):
        raise UnsafePickleError("refusing to unpickle a persistent id")


def restricted_loads(data: bytes):
    """Unpickle ``data`` allowing only numpy arrays, dicts, lists, strings and numbers.

    Raises:
        UnsafePickleError: a disallowed global was referenced (nothing was called).
        pickle.UnpicklingError, EOFError, ValueError, ...: malformed data.
    """
    return RestrictedUnpickler(io.BytesIO(data)).load()


def read_npy_header(fh, path) -> tuple:
    """(shape, fortran_order, dtype) from the header of an open ``.npy`` file (versions 1.0 and 2.0).

    Raises InputError for another version; numpy's ValueError for a malformed header.
    """
    version = npformat.read_magic(fh)
    if version == (1, 0):
        return npformat.read_array_header_1_0(fh)
    if version == (2, 0):
        return npformat.read_array_header_2_0(fh)
    raise InputError(path, f"unsupported .npy format version {version[0]}.{version[1]}")


def load_untrusted_npy(path):
    """Read a ``.npy`` file that may hold a pickled object, safely.

    Args:
        path: the file.

    Returns:
        For an object array: the unpickled array, unwrapped to its single element when 0-d (e.g. the
        dict of MDM's ``results.npy``). For a plain numeric array: the array (read without pickle).

    Raises:
        InputError: not a ``.npy`` file, truncated, malformed, or referencing a disallowed global.
    """
    try:
        with open(path, "rb") as fh:
            shape, fortran, dtype = read_npy_header(fh, path)
            if not dtype.hasobject:
                count = int(np.prod(shape)) if shape else 1
                data = np.fromfile(fh, dtype=dtype, count=count)
                if data.size != count:
                    raise InputError(path, f"truncated .npy file: {data.size} of {count} values")
                return data.reshape(shape, order="F" if fortran else "C")
            payload = fh.read()
    except InputError:
        raise
    except (ValueError, *DAMAGED_FILE_ERRORS) as err:
        raise InputError(path, f"not a readable .npy file ({err})") from None
    try:
        obj = restricted_loads(payload)
    except UnsafePickleError as err:
        raise InputError(path, str(err)) from None
    except Exception as err:  # malformed pickles raise many types; none of them run code
        raise InputError(path, f"truncated or corrupt pickled .npy payload ({type(err).__name__}: {err})") from None
    if not isinstance(obj, np.ndarray) or obj.shape != tuple(shape):
        raise InputError(path, "pickled .npy payload does not match its header")
    return obj.item() if obj.shape == () else obj
