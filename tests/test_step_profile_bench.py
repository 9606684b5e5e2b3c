"""The step profiler's bookkeeping (``benchmarks/step_profile.py``): Warp's timing results summed by kernel and by
the module that defines each kernel, per env step. The profiling itself needs CUDA (Warp times no CPU kernels)."""

import importlib
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import step_profile  # noqa: E402


def _result(name, ms):
    return SimpleNamespace(name=name, elapsed=ms)


def test_timings_are_summed_by_module_and_kernel_per_step():
    results = [_result("forward kernel solve_a1b2c3d4", 3.0), _result("solve_a1b2c3d4", 1.0),  # a unique module's
               _result("forward kernel collide_0000ffff", 2.0), _result("forward kernel mystery_12345678", 0.5),
               _result("memcpy DtoD", 0.25), _result("memset", 0.25)]
    modules = {"solve": "mujoco_warp._src.solver", "collide": "mujoco_warp._src.collision_driver"}
    out = step_profile.group_timings(results, modules, steps=2)
    assert out["by_module"] == {"mujoco_warp._src.solver": 2.0, "mujoco_warp._src.collision_driver": 1.0,
                                "(other kernels)": 0.25, "(copies and memsets)": 0.25}
    assert list(out["by_module"])[0] == "mujoco_warp._src.solver"  # largest first
    assert out["by_kernel"]["solve"] == 2.0 and out["launches"]["solve"] == 1.0
    assert out["total_ms"] == pytest.approx(3.5)


def test_kernel_keys_lose_prefix_suffix_and_hash():
    assert step_profile.kernel_key("forward kernel _nxn_broadphase__locals__kernel_9b43d028") == \
        "_nxn_broadphase__locals__kernel"
    assert step_profile.kernel_key("_qLD_acc__locals__kernel_2dad5e89") == "_qLD_acc__locals__kernel"
    assert step_profile.kernel_key("step_cuda_kernel_forward") == "step"
    assert step_profile.kernel_key("plain") == "plain"


def test_kernel_modules_names_the_module_of_a_factorys_kernel():
    """MuJoCo Warp's kernel factories put each kernel in a Warp module of its own ("unique"); the profile groups it
    under the Python module of the factory, as it does MuJoCo Warp's plain kernels."""
    importlib.import_module("mujoco_warp")  # defines its plain kernels on import
    smooth = importlib.import_module("mujoco_warp._src.smooth")
    smooth._qLD_acc(0, False)  # a factory's kernel, made as a model build makes it
    modules = step_profile.kernel_modules()
    assert modules["_qLD_acc__locals__kernel"] == "mujoco_warp._src.smooth"
    assert any(m == "mujoco_warp._src.solver" for m in modules.values())
