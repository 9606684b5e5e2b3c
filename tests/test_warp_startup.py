"""Warp start-up: the native no-driver warning is dropped from stderr, other output kept; a CUDA device asked for
on a machine without one is a one-line error."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
import warp as wp

from morph_warp.doctor import DoctorReport, format_report
from morph_warp.kernels.runtime import NO_CUDA_DRIVER_LINE, call_dropping_stderr_lines, warp_device


def _native_writes():
    os.write(2, b"before\n" + NO_CUDA_DRIVER_LINE + b" GPU execution will not be available.\nafter\n")
    return 7


def test_dropping_keeps_other_lines_and_the_value(capfd):
    assert call_dropping_stderr_lines(_native_writes, NO_CUDA_DRIVER_LINE) == 7
    err = capfd.readouterr().err
    assert err == "before\nafter\n"


def test_dropping_restores_stderr_after_an_exception(capfd):
    def fails():
        os.write(2, b"partial\n")
        raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        call_dropping_stderr_lines(fails, NO_CUDA_DRIVER_LINE)
    os.write(2, b"later\n")
    assert capfd.readouterr().err == "partial\nlater\n"


def test_start_up_prints_no_driver_warning():
    """A fresh process: the first Warp start-up goes through init_warp (on a machine without a driver Warp's
    native library writes the warning there; on one with a driver there is none to drop)."""
    code = "from morph_warp.kernels.runtime import init_warp, warp_device; init_warp(); print(warp_device('cpu'))"
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "cpu"
    assert NO_CUDA_DRIVER_LINE.decode() not in run.stderr


@pytest.mark.skipif(wp.get_cuda_device_count() > 0, reason="this machine has a CUDA device")
def test_cuda_without_a_device_is_one_line(capfd):
    with pytest.raises(ValueError) as info:
        warp_device("cuda")
    message = str(info.value)
    assert message.startswith("unknown Warp device 'cuda'; this machine has: cpu") and "\n" not in message
    if wp.get_cuda_driver_version() is None:
        assert message.endswith("(Warp found no CUDA driver)")
    assert "Warp CUDA error" not in capfd.readouterr().err  # Warp's own lookup was not tried


def _report(cuda_driver: bool) -> DoctorReport:
    return DoctorReport(versions={"python": "3"}, devices={
        "torch": {"cuda_available": False, "cuda_devices": []},
        "warp": {"devices": ["cpu"], "cuda_devices": [], "cuda_driver": cuda_driver}})


def test_doctor_text_names_a_missing_driver():
    assert "  warp:  cpu (no CUDA driver found)" in format_report(_report(False)).splitlines()
    assert "  warp:  cpu" in format_report(_report(True)).splitlines()
