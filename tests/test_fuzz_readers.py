"""Property-based fuzzing of every motion reader (``read_motions`` with each ``format=`` and auto-detection).

Every input must end in ``InputError`` with a one-line message or in a list of valid Motions
(finite joints, (T >= 1, 22|24, 3)); never another exception, a hang (a 20 s alarm per case) or an
executed pickle payload. ``CASES`` counts the cases tried; the last test prints the totals.
"""

from __future__ import annotations

import builtins
import io
import os
import pickle
import signal
import subprocess
import tempfile
import zipfile
from collections import Counter
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from morph_warp.errors import InputError
from morph_warp.motion import quat
from morph_warp.motion.formats import FORMATS, read_motions, write_motions
from morph_warp.motion.formats import refined as refined_format
from morph_warp.motion.kinematics import forward_kinematics
from morph_warp.motion.motion import Motion

CASES: Counter = Counter()
FORMAT_CHOICES = [None, *FORMATS]  # None: auto-detection
SUFFIXES = [".npy", ".npz", ".bvh", ""]
CASE_TIMEOUT_S = 20
MAX_FRAMES = 2000

SETTINGS = settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None)


class Hang(Exception):
    """Raised by the alarm when one read takes longer than CASE_TIMEOUT_S."""


def _alarm(signum, frame):
    raise Hang(f"read_motions ran longer than {CASE_TIMEOUT_S} s")


def check_read(path, fmt, counter: str) -> list[Motion] | None:
    """Read ``path`` with ``fmt``; assert the outcome is a valid Motion list or a one-line InputError."""
    CASES[counter] += 1
    previous = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(CASE_TIMEOUT_S)
    try:
        motions = read_motions(path, format=fmt)
    except InputError as err:
        message = str(err)
        assert message and "\n" not in message, f"InputError message is not one line: {message!r}"
        return None
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    assert isinstance(motions, list) and motions, f"reader returned {motions!r}"
    for m in motions:
        assert isinstance(m, Motion)
        assert m.joints.ndim == 3 and m.joints.shape[0] >= 1 and m.joints.shape[1] in (22, 24)
        assert m.joints.shape[2] == 3
        assert np.all(np.isfinite(m.joints)), "reader returned non-finite joints"
        assert np.isfinite(m.fps) and m.fps > 0
        if m.rotations is not None:
            assert m.rotations.shape == (m.frame_count, m.skeleton.joint_count, 4)
            assert m.root_translation.shape == (m.frame_count, 3)
    return motions


# regressions of reader bugs the fuzzing found (fixed)
@pytest.mark.parametrize("fmt", ["ours", "refined"])
def test_npz_reader_on_npy_is_refused(tmp_path, fmt):
    path = tmp_path / "joints.npy"
    np.save(path, np.zeros((4, 22, 3), np.float32))
    with pytest.raises(InputError):
        read_motions(path, format=fmt)


@pytest.mark.parametrize("fmt", ["humanml3d", "features263"])
def test_npy_reader_on_bad_zip_is_refused(tmp_path, fmt):
    path = tmp_path / "half.npz"
    np.savez(path, poses=np.zeros((4, 72)), trans=np.zeros((4, 3)))
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(InputError):
        read_motions(path, format=fmt)


def test_bvh_nan_offset_is_refused(tmp_path):
    tokens = seed_files()["bvh"].decode().split(" ")
    tokens[int(0.125 * len(tokens))] = "nan"  # the hypothesis-found case: edits=[(0.125, 'nan')]
    path = tmp_path / "m.bvh"
    path.write_text(" ".join(tokens))
    with pytest.raises(InputError):
        read_motions(path)


# ------------------------------------------------------------------------------------------ valid seeds

def _motion(rng, frames: int, joints: int = 24, rotations: bool = True, name: str = "clip") -> Motion:
    rot = quat.random((frames, 24), rng, max_angle=1.0)
    root = rng.normal(size=(frames, 3)) * 0.1 + np.array([0.0, 0.0, 0.9])
    _, pos = forward_kinematics(rot, root)
    if not rotations:
        return Motion(joints=pos[:, :joints], fps=20.0, name=name)
    return Motion(joints=pos, fps=30.0, rotations=rot, root_translation=root, name=name, condition="walk")


def _refined_clip(rng, frames: int) -> refined_format.RefinedClip:
    m = _motion(rng, frames)
    body_q = np.concatenate([m.joints, np.tile([0.0, 0.0, 0.0, 1.0], (frames, 24, 1))], axis=-1)
    metrics = {"penetrate_mm": 1.0, "float_mm": 2.0}
    return refined_format.RefinedClip(
        name="r", condition="walk", fps=30.0, input_joints=m.joints, refined_joints=m.joints, refined_body_q=body_q,
        refined_rotations=m.rotations, refined_root_translation=m.root_translation, mpjpe_mm=3.0, accepted=True,
        failed=False, simulated_frames=frames, metrics_before=metrics, metrics_after=metrics,
    )


@lru_cache(maxsize=1)
def seed_files() -> dict[str, bytes]:
    """Valid files of every format (bytes), written by ``write_motions``, ``np.save`` and the refined writer."""
    rng = np.random.default_rng(0)
    tmp = Path(tempfile.mkdtemp(prefix="fuzz_seeds_"))
    write_motions(tmp / "h.npy", _motion(rng, 12, joints=22, rotations=False))
    write_motions(tmp / "o.npz", [_motion(rng, 10), _motion(rng, 6, joints=22, rotations=False, name="b")])
    write_motions(tmp / "b.bvh", _motion(rng, 8))
    np.save(tmp / "f.npy", (rng.normal(size=(10, 263)) * 0.1).astype(np.float32))
    mdm = {
        "motion": rng.normal(size=(2, 22, 3, 15)).astype(np.float32),
        "text": ["a person walks", "a person jumps"],
        "lengths": np.array([15, 9]),
        "num_samples": 2,
        "num_repetitions": 1,
    }
    np.save(tmp / "m.npy", mdm, allow_pickle=True)
    np.savez(tmp / "a.npz", poses=rng.normal(size=(9, 72)) * 0.2, trans=rng.normal(size=(9, 3)),
             mocap_framerate=np.array(60.0))
    refined_format.write(tmp / "r.npz", [_refined_clip(rng, 7)], meta={"tau_m": 0.5})
    names = {"humanml3d": "h.npy", "ours": "o.npz", "bvh": "b.bvh", "features263": "f.npy", "mdm": "m.npy",
             "amass": "a.npz", "refined": "r.npz"}
    return {fmt: (tmp / name).read_bytes() for fmt, name in names.items()}


SEED_SUFFIX = {"humanml3d": ".npy", "ours": ".npz", "bvh": ".bvh", "features263": ".npy", "mdm": ".npy",
               "amass": ".npz", "refined": ".npz"}


def test_seeds_are_valid():
    """The unmodified seeds read back, by auto-detection and by name (so mutations start from valid files)."""
    with tempfile.TemporaryDirectory() as d:
        for fmt, data in seed_files().items():
            path = Path(d) / f"seed{SEED_SUFFIX[fmt]}"
            path.write_bytes(data)
            for choice in (None, fmt):
                motions = check_read(path, choice, "seeds")
                assert motions is not None, f"valid {fmt} seed was refused"
                assert motions[0].source["format"] == fmt


# ------------------------------------------------------------------------------------ random npy arrays

DTYPES = ["float16", "float32", "float64", "int8", "int32", "int64", "uint8", "bool", "complex64", "<U4", ">f8"]
SPECIAL_TAILS = [(22, 3), (24, 3), (263,), (22, 3, 1), (21, 3), (262,), (3,), ()]
LENGTHS = [0, 1, 2, 3, 7, MAX_FRAMES]


@st.composite
def npy_arrays(draw):
    dtype = np.dtype(draw(st.sampled_from(DTYPES)))
    if draw(st.booleans()):
        shape = (draw(st.sampled_from(LENGTHS)), *draw(st.sampled_from(SPECIAL_TAILS)))
    else:
        shape = tuple(draw(st.lists(st.integers(0, 12), max_size=4)))
    if int(np.prod(shape)) > MAX_FRAMES * 263:
        shape = (1, *shape[1:])
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    scale = draw(st.sampled_from([1e-3, 1.0, 1e3, 1e30]))
    values = rng.normal(size=shape) * scale
    if dtype.kind in "fc" and values.size and draw(st.booleans()):
        bad = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
        flat = values.reshape(-1)
        flat[rng.integers(0, flat.size, size=draw(st.integers(1, 3)))] = bad
    if dtype.kind == "U":
        return values.astype(str).astype(dtype)
    with np.errstate(all="ignore"):
        return values.astype(dtype)


@SETTINGS
@given(array=npy_arrays(), fmt=st.sampled_from(FORMAT_CHOICES), suffix=st.sampled_from([".npy", ""]))
def test_random_npy_arrays(array, fmt, suffix):
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"x{suffix}"
        with open(path, "wb") as fh:
            np.save(fh, array, allow_pickle=False)
        check_read(path, fmt, "random_npy")


# --------------------------------------------------------------------------- truncated and corrupt files

@SETTINGS
@given(seed=st.sampled_from(sorted(SEED_SUFFIX)), cut=st.floats(0.0, 1.0, exclude_max=True),
       fmt=st.sampled_from(FORMAT_CHOICES))
def test_truncated_files(seed, cut, fmt):
    data = seed_files()[seed]
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"t{SEED_SUFFIX[seed]}"
        path.write_bytes(data[: int(cut * len(data))])
        check_read(path, fmt, "truncated")


@SETTINGS
@given(seed=st.sampled_from(sorted(SEED_SUFFIX)),
       flips=st.lists(st.tuples(st.floats(0.0, 1.0, exclude_max=True), st.integers(0, 255)), min_size=1, max_size=8),
       fmt=st.sampled_from(FORMAT_CHOICES), suffix=st.sampled_from([None, *SUFFIXES]))
def test_byte_corrupted_files(seed, flips, fmt, suffix):
    data = bytearray(seed_files()[seed])
    for where, value in flips:
        data[int(where * len(data))] = value
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"c{SEED_SUFFIX[seed] if suffix is None else suffix}"
        path.write_bytes(bytes(data))
        check_read(path, fmt, "corrupted")


BVH_TOKENS = ["nan", "inf", "-inf", "1e309", "-1", "0", "3", "999999999", "abc", "{", "}", "JOINT", "End",
              "Site", "CHANNELS", "Frames:", "MOTION", ""]


@SETTINGS
@given(edits=st.lists(st.tuples(st.floats(0.0, 1.0, exclude_max=True), st.sampled_from(BVH_TOKENS)),
                      min_size=1, max_size=6),
       fmt=st.sampled_from([None, "bvh"]))
def test_bvh_token_mutations(edits, fmt):
    tokens = seed_files()["bvh"].decode().split(" ")
    for where, token in edits:
        tokens[int(where * len(tokens))] = token
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "m.bvh"
        path.write_text(" ".join(tokens))
        check_read(path, fmt, "bvh_tokens")


# --------------------------------------------------------------------------------------- npz wrong keys

NPZ_KEYS = ["poses", "trans", "mocap_framerate", "mocap_frame_rate", "betas", "format", "version", "clip_count",
            "clip_0000/joints", "clip_0000/fps", "clip_0000/name", "clip_0000/rotations",
            "clip_0000/root_translation", "clip_0000/skeleton_parents", "up_axis", "meta_json", "motion", "x"]
NPZ_VALUES = st.one_of(
    st.sampled_from(["morph-warp-motion", "morph-warp-refined", "Z", "{}", "not json", ""]).map(np.array),
    st.sampled_from([1, 0, -1, 2, 10**6, 60]).map(lambda v: np.array(v, np.int64)),
    st.sampled_from([np.nan, np.inf, 30.0, -5.0, 0.0]).map(np.array),
    st.tuples(st.sampled_from(LENGTHS), st.sampled_from([(72,), (156,), (3,), (22, 3), (24, 3), (24, 4), (24,)]),
              st.sampled_from(["float32", "float64", "int16", "bool"]), st.booleans()).map(
        lambda t: _small_array(*t)),
)


def _small_array(frames, tail, dtype, poison):
    a = np.random.default_rng(frames).normal(size=(min(frames, 50), *tail)) * 0.1
    if poison and a.size:
        a.reshape(-1)[0] = np.nan
    return a.astype(dtype)


@SETTINGS
@given(content=st.dictionaries(st.sampled_from(NPZ_KEYS), NPZ_VALUES, max_size=7),
       base=st.sampled_from([None, "ours", "amass", "refined"]), fmt=st.sampled_from(FORMAT_CHOICES))
def test_npz_wrong_keys(content, base, fmt):
    with tempfile.TemporaryDirectory() as d:
        arrays = {}
        if base is not None:  # start from a valid file and override / add keys
            with np.load(io.BytesIO(seed_files()[base]), allow_pickle=False) as npz:
                arrays = {k: npz[k] for k in npz.files}
        arrays.update(content)
        path = Path(d) / "k.npz"
        np.savez(path, **arrays)
        check_read(path, fmt, "npz_keys")


@SETTINGS
@given(base=st.sampled_from(["ours", "amass", "refined"]), data=st.data(), fmt=st.sampled_from(FORMAT_CHOICES))
def test_npz_missing_keys(base, data, fmt):
    with np.load(io.BytesIO(seed_files()[base]), allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    drop = data.draw(st.lists(st.sampled_from(sorted(arrays)), min_size=1, max_size=4, unique=True))
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "k.npz"
        np.savez(path, **{k: v for k, v in arrays.items() if k not in drop})
        check_read(path, fmt, "npz_missing")


# ------------------------------------------------------------------------------------ malicious pickles

MARKER_DIR = Path(tempfile.mkdtemp(prefix="fuzz_marker_"))
MARKER = MARKER_DIR / "payload_ran"


class _Reduce:
    """An object whose pickle calls ``func(*args)`` on load."""

    def __init__(self, func, args):
        self.func, self.args = func, args

    def __reduce__(self):
        return self.func, self.args


PAYLOADS = {
    "os.system": lambda: _Reduce(os.system, (f"touch {MARKER}",)),
    "subprocess.call": lambda: _Reduce(subprocess.call, (["touch", str(MARKER)],)),
    "subprocess.Popen": lambda: _Reduce(subprocess.Popen, (["touch", str(MARKER)],)),
    "exec": lambda: _Reduce(builtins.exec, (f"open({str(MARKER)!r}, 'w').close()",)),
    "eval": lambda: _Reduce(builtins.eval, (f"open({str(MARKER)!r}, 'w')",)),
    "open": lambda: _Reduce(builtins.open, (str(MARKER), "w")),
}


def _wrap(payload, how: str):
    good = np.zeros((1, 22, 3, 4), np.float32)
    return {
        "bare": payload,
        "motion": {"motion": payload},
        "text": {"motion": good, "text": [payload]},
        "extra": {"motion": good, "lengths": np.array([4]), "extra": payload},
        "list": [payload, {"motion": good}],
        "array": {"motion": np.array([payload], dtype=object)},
    }[how]


def _pickled_npy(obj, protocol: int) -> bytes:
    """An ``.npy`` file of a 0-d object array holding ``obj`` (what ``np.save`` writes for a dict)."""
    buf = io.BytesIO()
    header = {"descr": "|O", "fortran_order": False, "shape": ()}
    np.lib.format.write_array_header_1_0(buf, header)
    pickle.dump(np.array(obj if not isinstance(obj, np.ndarray) else obj, dtype=object), buf, protocol=protocol)
    return buf.getvalue()


def _container(obj, protocol: int, container: str) -> tuple[bytes, str]:
    if container == "npy":
        return _pickled_npy(obj, protocol), ".npy"
    if container == "raw":  # a bare pickle stream named .npy
        return pickle.dumps(obj, protocol=protocol), ".npy"
    buf = io.BytesIO()  # an npz whose member is a pickled object array
    with zipfile.ZipFile(buf, "w") as zf:
        for key in ("poses", "trans", "format"):
            zf.writestr(f"{key}.npy", _pickled_npy(obj, protocol))
    return buf.getvalue(), ".npz"


def test_payloads_would_run_if_unpickled_unsafely():
    """The payloads are live: plain ``pickle.loads`` of each creates the marker (so the next test can fail)."""
    for name, make in PAYLOADS.items():
        MARKER.unlink(missing_ok=True)
        obj = pickle.loads(pickle.dumps(make()))
        if isinstance(obj, subprocess.Popen):
            obj.wait()
        if hasattr(obj, "close"):
            obj.close()
        assert MARKER.exists(), f"payload {name} did not run under plain pickle"
    MARKER.unlink(missing_ok=True)


@SETTINGS
@given(payload=st.sampled_from(sorted(PAYLOADS)),
       how=st.sampled_from(["bare", "motion", "text", "extra", "list", "array"]),
       protocol=st.integers(0, pickle.HIGHEST_PROTOCOL), container=st.sampled_from(["npy", "raw", "npz"]),
       fmt=st.sampled_from(FORMAT_CHOICES))
def test_malicious_pickles_never_run(payload, how, protocol, container, fmt):
    MARKER.unlink(missing_ok=True)
    data, suffix = _container(_wrap(PAYLOADS[payload](), how), protocol, container)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"evil{suffix}"
        path.write_bytes(data)
        result = check_read(path, fmt, "pickles")
    assert not MARKER.exists(), f"pickle payload {payload} ({how}, protocol {protocol}, {container}) ran"
    assert result is None, "a file carrying a code-running pickle was accepted"


# ------------------------------------------------------------------------------------------------ totals

def test_zz_report_case_counts():
    """Prints the number of cases tried per test (run after the others: pytest keeps file order)."""
    total = sum(CASES.values())
    print(f"\nfuzz cases tried: {total} " + ", ".join(f"{k}={v}" for k, v in sorted(CASES.items())))
    if total == 0:
        pytest.skip("no fuzz test ran in this session")
    assert not MARKER.exists()


def _npz_bytes_with(poses_npy: bytes) -> bytes:
    """A valid zip archive holding an AMASS-like npz whose poses.npy member is ``poses_npy``."""
    import io

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("poses.npy", poses_npy)
        for name, arr in (("trans", np.zeros((4, 3))), ("mocap_framerate", np.array(30.0))):
            member = io.BytesIO()
            np.save(member, arr)
            zf.writestr(f"{name}.npy", member.getvalue())
    return buf.getvalue()


# regressions of what the fuzzing found: numpy tokenizes a header it cannot parse (an unclosed bracket
# raised tokenize.TokenError), and zipfile raises RuntimeError for a member flagged as encrypted
@pytest.mark.parametrize("fmt", [None, "amass", "ours"])
def test_npz_member_with_an_unclosed_header_bracket_is_refused(tmp_path, fmt):
    import io

    member = io.BytesIO()
    np.save(member, np.zeros((4, 72)))
    npy = member.getvalue()
    close = npy.index(b"}")  # the header dict's closing brace becomes an opening bracket
    path = tmp_path / "m.npz"
    path.write_bytes(_npz_bytes_with(npy[:close] + b"(" + npy[close + 1:]))
    with pytest.raises(InputError):
        read_motions(path, format=fmt)


@pytest.mark.parametrize("fmt", [None, "amass", "ours"])
def test_npz_member_flagged_encrypted_is_refused(tmp_path, fmt):
    import io

    member = io.BytesIO()
    np.save(member, np.zeros((4, 72)))
    data = bytearray(_npz_bytes_with(member.getvalue()))
    central = data.index(b"PK\x01\x02")  # the first central-directory entry: poses.npy
    data[central + 8] |= 0x01  # general-purpose flag bit 0: encrypted
    path = tmp_path / "m.npz"
    path.write_bytes(bytes(data))
    with pytest.raises(InputError):
        read_motions(path, format=fmt)


@pytest.mark.parametrize("fmt", [None, "humanml3d", "mdm", "features263"])
def test_npy_with_an_unclosed_header_bracket_is_refused(tmp_path, fmt):
    import io

    member = io.BytesIO()
    np.save(member, np.zeros((4, 22, 3), np.float32))
    npy = member.getvalue()
    close = npy.index(b"}")
    path = tmp_path / "h.npy"
    path.write_bytes(npy[:close] + b"(" + npy[close + 1:])
    with pytest.raises(InputError):
        read_motions(path, format=fmt)
