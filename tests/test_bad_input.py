"""Every kind of unusable input raises InputError(path, one-line problem), and nothing pickled runs."""

import io
import os
import pickle
from collections import OrderedDict

import numpy as np
import pytest
from numpy.lib import format as npformat

from morph_warp.errors import InputError
from morph_warp.motion.formats import detect_format, read_motions, write_motions
from morph_warp.motion.formats.safe_pickle import ALLOWED_GLOBALS, load_untrusted_npy
from morph_warp.motion.motion import Motion


def _raises(path, match, **kwargs) -> InputError:
    with pytest.raises(InputError, match=match) as info:
        read_motions(path, **kwargs)
    err = info.value
    assert "\n" not in str(err)
    assert err.path == str(path)
    return err


def _write_object_npy(path, payload: bytes):
    """A .npy with an object-dtype header followed by an arbitrary pickle payload."""
    with open(path, "wb") as fh:
        npformat.write_array_header_1_0(fh, {"descr": "|O", "fortran_order": False, "shape": ()})
        fh.write(payload)


class _RunsShellCommand:
    def __init__(self, command: str):
        self.command = command

    def __reduce__(self):
        return (os.system, (self.command,))


def _mdm_dict(n=2, frames=10):
    rng = np.random.default_rng(0)
    return {
        "motion": rng.normal(size=(n, 22, 3, frames)).astype(np.float32),
        "text": ["a person walks"] * n,
        "lengths": np.full(n, frames),
        "num_samples": n,
        "num_repetitions": 1,
    }


# ---------------------------------------------------------------------------------- files and formats


def test_missing_file(tmp_path):
    _raises(tmp_path / "nope.npy", "no such file")
    _raises(tmp_path / "nope.npy", "no such file", format="humanml3d")


def test_directory_is_not_a_file(tmp_path):
    _raises(tmp_path, "not a regular file")


def test_unknown_format_name(tmp_path):
    path = tmp_path / "a.npy"
    np.save(path, np.zeros((3, 22, 3)))
    _raises(path, "unknown format 'fbx'", format="fbx")


def test_unrecognised_file(tmp_path):
    path = tmp_path / "notes.txt"
    path.write_text("hello")
    _raises(path, "unrecognised motion file")


def test_unrecognised_array_shape(tmp_path):
    path = tmp_path / "kit.npy"
    np.save(path, np.zeros((10, 21, 3)))
    _raises(path, r"unrecognised .npy array shape \(10, 21, 3\)")


def test_unrecognised_npz(tmp_path):
    path = tmp_path / "other.npz"
    np.savez(path, foo=np.zeros(3))
    _raises(path, r"unrecognised .npz contents \(keys: foo\)")


def test_truncated_numeric_npy(tmp_path):
    path = tmp_path / "cut.npy"
    np.save(path, np.zeros((50, 22, 3), dtype=np.float32))
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    _raises(path, "truncated")


def test_truncated_header(tmp_path):
    path = tmp_path / "cut.npy"
    np.save(path, np.zeros((50, 22, 3), dtype=np.float32))
    path.write_bytes(path.read_bytes()[:20])
    _raises(path, "not a readable .npy file")


def test_truncated_pickled_npy(tmp_path):
    path = tmp_path / "results.npy"
    np.save(path, _mdm_dict(), allow_pickle=True)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) - 200])
    _raises(path, "truncated or corrupt pickled")


def test_truncated_npz(tmp_path):
    path = tmp_path / "clip.npz"
    np.savez(path, poses=np.zeros((5, 72)), trans=np.zeros((5, 3)), mocap_framerate=30.0)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    _raises(path, "unreadable or truncated .npz")


def test_garbage_with_npz_extension(tmp_path):
    path = tmp_path / "clip.npz"
    path.write_bytes(b"\x00\x01garbage" * 10)
    _raises(path, "not a valid .npz file")


# ---------------------------------------------------------------------------------- array contents


@pytest.mark.parametrize("shape", [(10, 22, 2), (10, 24, 3), (10, 66)])
def test_wrong_joint_shape_with_explicit_format(tmp_path, shape):
    path = tmp_path / "j.npy"
    np.save(path, np.zeros(shape, dtype=np.float32))
    _raises(path, r"joints must have shape \(T, 22, 3\)", format="humanml3d")


def test_wrong_feature_shape(tmp_path):
    path = tmp_path / "f.npy"
    np.save(path, np.zeros((10, 251), dtype=np.float32))
    _raises(path, r"features must have shape \(T, 263\)", format="features263")


def test_nan_joints(tmp_path):
    a = np.zeros((10, 22, 3), dtype=np.float32)
    a[3, 4, 1] = np.nan
    path = tmp_path / "nan.npy"
    np.save(path, a)
    _raises(path, "1 NaN or Inf")


def test_inf_features(tmp_path):
    a = np.zeros((10, 263), dtype=np.float32)
    a[0, 0] = np.inf
    path = tmp_path / "inf.npy"
    np.save(path, a)
    _raises(path, "NaN or Inf")


@pytest.mark.parametrize("shape", [(0, 22, 3), (0, 263)])
def test_zero_frames(tmp_path, shape):
    path = tmp_path / "empty.npy"
    np.save(path, np.zeros(shape, dtype=np.float32))
    _raises(path, "zero frames")


def test_bad_fps_argument(tmp_path):
    path = tmp_path / "a.npy"
    np.save(path, np.zeros((3, 22, 3), dtype=np.float32))
    _raises(path, "fps must be a positive number", fps=-5)
    _raises(path, "fps must be a positive number", fps=float("nan"))


# ---------------------------------------------------------------------------------- AMASS


def test_amass_without_framerate_needs_fps(tmp_path):
    path = tmp_path / "clip.npz"
    np.savez(path, poses=np.zeros((4, 72)), trans=np.zeros((4, 3)))
    _raises(path, "no 'mocap_framerate'; pass the frame rate with fps=")
    (m,) = read_motions(path, fps=60)
    assert m.fps == 60.0 and m.source["fps_stored"] is None


def test_amass_bad_shapes_and_values(tmp_path):
    path = tmp_path / "clip.npz"
    np.savez(path, poses=np.zeros((4, 70)), trans=np.zeros((4, 3)), mocap_framerate=30)
    _raises(path, r"poses must have shape \(T, 72\|156\|165\)")
    np.savez(path, poses=np.zeros((4, 72)), trans=np.zeros((5, 3)), mocap_framerate=30)
    _raises(path, r"trans must have shape \(4, 3\)")
    poses = np.zeros((4, 72))
    poses[1, 5] = np.nan
    np.savez(path, poses=poses, trans=np.zeros((4, 3)), mocap_framerate=30)
    _raises(path, "poses contains 1 NaN")
    np.savez(path, poses=np.zeros((4, 72)), trans=np.zeros((4, 3)), mocap_framerate=0.0)
    _raises(path, "fps must be a positive number")
    np.savez(path, poses=np.zeros((4, 72)), mocap_framerate=30)
    _raises(path, "no 'trans' array", format="amass")


def test_npz_with_pickled_objects_is_refused(tmp_path):
    path = tmp_path / "clip.npz"
    # arrays we never touch stay unread; one we need that is pickled is refused, not unpickled
    poses = np.empty((1,), dtype=object)
    poses[0] = {"a": 1}
    np.savez(path, poses=poses, trans=np.zeros((4, 3)), mocap_framerate=30.0, extra=poses)
    _raises(path, "pickled objects")


# ---------------------------------------------------------------------------------- pickles (MDM)


def test_pickle_calling_os_system_is_refused_and_does_not_run(tmp_path):
    marker = tmp_path / "pwned"
    path = tmp_path / "results.npy"
    _write_object_npy(path, pickle.dumps(_RunsShellCommand(f"touch {marker}"), protocol=3))
    err = _raises(path, r"refusing to unpickle (posix|nt|os)\.system")
    assert "only numpy arrays, dicts, lists, strings and numbers are allowed" in str(err)
    with pytest.raises(InputError, match="refusing to unpickle"):
        detect_format(path)
    with pytest.raises(InputError, match="refusing to unpickle"):
        read_motions(path, format="mdm")
    assert not marker.exists()
    # control: the same payload is live under an unrestricted unpickler
    control = tmp_path / "control"
    pickle.loads(pickle.dumps(_RunsShellCommand(f"touch {control}"), protocol=3))
    assert control.exists()


def test_pickle_nested_in_mdm_dict_is_refused(tmp_path):
    marker = tmp_path / "pwned"
    data = _mdm_dict()
    data["text"] = [_RunsShellCommand(f"touch {marker}")] * 2
    payload = io.BytesIO()
    pickle.dump(np.array(data, dtype=object), payload, protocol=3)
    path = tmp_path / "results.npy"
    _write_object_npy(path, payload.getvalue())
    _raises(path, "refusing to unpickle")
    assert not marker.exists()


@pytest.mark.parametrize("obj", [OrderedDict(a=1), {1, 2}, eval], ids=["OrderedDict", "set", "eval"])
def test_other_globals_are_refused(tmp_path, obj):
    # even harmless non-numpy globals are refused: the allow-list is numpy's array machinery only
    path = tmp_path / "results.npy"
    _write_object_npy(path, pickle.dumps(obj, protocol=2))
    _raises(path, "refusing to unpickle")


def test_allow_list_is_numpy_only():
    assert {m.split(".")[0] for m, _ in ALLOWED_GLOBALS} == {"numpy"}
    assert ("numpy.core.multiarray", "_reconstruct") in ALLOWED_GLOBALS
    assert ("numpy._core.multiarray", "_reconstruct") in ALLOWED_GLOBALS


def test_safe_loader_reads_numpy_scalars_and_strings(tmp_path):
    path = tmp_path / "ok.npy"
    data = {"a": np.arange(3, dtype=np.int16), "b": np.float64(2.5), "c": ["x", 1, 2.0], "d": (b"raw", None, True)}
    np.save(path, data, allow_pickle=True)
    got = load_untrusted_npy(path)
    np.testing.assert_array_equal(got["a"], data["a"])
    assert got["b"] == 2.5 and got["c"] == ["x", 1, 2.0] and got["d"] == (b"raw", None, True)


def test_pickled_npy_that_is_not_mdm(tmp_path):
    path = tmp_path / "results.npy"
    np.save(path, {"foo": 1}, allow_pickle=True)
    _raises(path, "not an MDM results dict")
    _raises(path, "not an MDM results file", format="mdm")


def test_mdm_bad_contents(tmp_path):
    path = tmp_path / "results.npy"
    d = _mdm_dict()
    d["motion"] = d["motion"][:, :21]
    np.save(path, d, allow_pickle=True)
    _raises(path, r"motion must have shape \(T, 22, 3, any\)")
    d = _mdm_dict()
    d["lengths"] = np.array([10, 11])
    np.save(path, d, allow_pickle=True)
    _raises(path, "'lengths' must be between 1 and 10")
    d = _mdm_dict()
    d["text"] = ["only one"]
    np.save(path, d, allow_pickle=True)
    _raises(path, "'text' must be a list of 2 strings")
    d = _mdm_dict()
    d["motion"][1, 0, 0, 0] = np.inf
    np.save(path, d, allow_pickle=True)
    _raises(path, "motion contains 1 NaN or Inf")


def test_numeric_npy_read_as_mdm(tmp_path):
    path = tmp_path / "j.npy"
    np.save(path, np.zeros((3, 22, 3)))
    _raises(path, "not an MDM results file", format="mdm")


def test_object_array_read_as_joints(tmp_path):
    path = tmp_path / "results.npy"
    np.save(path, _mdm_dict(), allow_pickle=True)
    _raises(path, "pickled objects where a numeric array was expected", format="humanml3d")


# ---------------------------------------------------------------------------------- ours and BVH


def test_ours_newer_version_is_refused(tmp_path):
    path = tmp_path / "clips.npz"
    write_motions(path, Motion(joints=np.zeros((3, 22, 3)), fps=20.0))
    with np.load(path) as npz:
        arrays = dict(npz)
    arrays["version"] = np.array(2)
    np.savez(path, **arrays)
    _raises(path, "version 2 is not supported")
    del arrays["clip_0000/joints"]
    arrays["version"] = np.array(1)
    np.savez(path, **arrays)
    _raises(path, "missing array 'clip_0000/joints'")


def _small_bvh(tmp_path) -> str:
    joints = np.random.default_rng(0).normal(size=(4, 22, 3))
    path = write_motions(tmp_path / "clip.bvh", Motion(joints=joints, fps=20.0))
    return path.read_text()


def test_bvh_without_motion_section(tmp_path):
    text = _small_bvh(tmp_path)
    path = tmp_path / "bad.bvh"
    path.write_text(text.split("MOTION")[0])
    _raises(path, "no MOTION section")


def test_bvh_truncated_motion(tmp_path):
    text = _small_bvh(tmp_path)
    path = tmp_path / "bad.bvh"
    path.write_text(text[: len(text) - 40])
    _raises(path, "expected 4 frames x 75 channels")


def test_bvh_non_smpl_joint(tmp_path):
    text = _small_bvh(tmp_path).replace("JOINT left_knee", "JOINT LeftLeg")
    path = tmp_path / "bad.bvh"
    path.write_text(text)
    _raises(path, "'LeftLeg' is not an SMPL joint")


def test_bvh_bad_values(tmp_path):
    text = _small_bvh(tmp_path)
    path = tmp_path / "bad.bvh"
    path.write_text(text.replace("Frame Time: 0.05", "Frame Time: 0"))
    _raises(path, "'Frame Time' must be positive")
    path.write_text(text + "abc\n")
    _raises(path, "not a number")
    path.write_text(text.replace("HIERARCHY", "HIERARCHY\nROOT"))
    _raises(path, "BVH: expected")


# ---------------------------------------------------------------------------------- writers


def test_writer_refusals(tmp_path):
    m = Motion(joints=np.zeros((3, 22, 3)), fps=20.0)
    with pytest.raises(InputError, match="cannot tell the format"):
        write_motions(tmp_path / "a.fbx", m)
    with pytest.raises(InputError, match="holds one clip, got 2"):
        write_motions(tmp_path / "a.npy", [m, m])
    with pytest.raises(InputError, match="holds one clip, got 2"):
        write_motions(tmp_path / "a.bvh", [m, m])
    with pytest.raises(InputError, match="format 'mdm' cannot be written"):
        write_motions(tmp_path / "a.npy", m, format="mdm")
    with pytest.raises(InputError, match="no motions"):
        write_motions(tmp_path / "a.npz", [])
    assert os.listdir(tmp_path) == []
