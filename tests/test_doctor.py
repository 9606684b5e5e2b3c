"""morph-warp doctor: the report on this checkout, asset checksum verification, the checksum file is current."""

from __future__ import annotations

import importlib.util
import json
import shutil
from pathlib import Path

import pytest

from morph_warp.cli.main import main
from morph_warp.doctor import CHECKSUM_FILE, asset_files, check_assets, parse_checksums, run_doctor

REPO = Path(__file__).resolve().parents[1]
ASSETS = REPO / "assets"


def _load_update_script():
    spec = importlib.util.spec_from_file_location("update_checksums", REPO / "scripts" / "update_checksums.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture
def asset_copy(tmp_path) -> Path:
    """A copy of the bundled asset files and their checksum file."""
    dst = tmp_path / "assets"
    for rel in asset_files(ASSETS) + [CHECKSUM_FILE]:
        (dst / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(ASSETS / rel, dst / rel)
    return dst


def test_doctor_passes_on_repo(tmp_path, capsys):
    out = tmp_path / "doctor.json"
    assert main(["doctor", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "all checks passed" in text and "warp-lang" in text and "kernel cache:" in text
    report = json.loads(out.read_text())
    assert report["ok"] is True and report["failures"] == []
    for name in ("python", "morph-warp", "numpy", "torch", "warp-lang", "newton", "mujoco", "mujoco-warp",
                 "rerun-sdk", "usd-core"):
        assert report["versions"][name], name
    assert "cpu" in report["devices"]["warp"]["devices"]
    assert isinstance(report["devices"]["warp"]["cuda_driver"], bool)
    assert isinstance(report["devices"]["torch"]["cuda_available"], bool)
    assert Path(report["kernel_cache"]["path"]).is_dir() and report["kernel_cache"]["bytes"] >= 0
    assert report["assets"]["files_checked"] == len(parse_checksums((ASSETS / CHECKSUM_FILE).read_text()))


def test_clean_copy_passes(asset_copy):
    assert check_assets(asset_copy) == []


def test_corrupted_asset_is_reported(asset_copy, capsys, monkeypatch):
    target = asset_copy / "smpl_neutral_skeleton.json"
    data = bytearray(target.read_bytes())
    data[len(data) // 2] ^= 0x01
    target.write_bytes(bytes(data))
    problems = check_assets(asset_copy)
    assert len(problems) == 1 and "smpl_neutral_skeleton.json checksum mismatch" in problems[0]
    assert "\n" not in problems[0]

    # the command reports it as one FAIL line on stderr and exits 2
    import morph_warp.doctor as doctor

    monkeypatch.setattr(doctor, "default_asset_dir", lambda: asset_copy)
    assert main(["doctor"]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("morph-warp doctor: FAIL")]
    assert len(err) == 1 and "smpl_neutral_skeleton.json" in err[0]


def test_missing_unlisted_and_bad_checksum_file(asset_copy):
    (asset_copy / "samples" / "README.md").unlink()
    (asset_copy / "extra.json").write_text("{}")
    problems = check_assets(asset_copy)
    assert any("samples/README.md is missing" in p for p in problems)
    assert any("extra.json is not listed" in p for p in problems)
    assert len(problems) == 2
    (asset_copy / CHECKSUM_FILE).write_text("not a checksum line\n")
    assert len(check_assets(asset_copy)) == 1 and "malformed" in check_assets(asset_copy)[0]
    (asset_copy / CHECKSUM_FILE).unlink()
    assert len(check_assets(asset_copy)) == 1 and "cannot read" in check_assets(asset_copy)[0]


def test_run_doctor_collects_failures(asset_copy):
    (asset_copy / "smpl_humanoid.xml").write_text("<mujoco/>")
    report = run_doctor(asset_copy)
    assert not report.ok and len(report.failures) == 1 and "smpl_humanoid.xml" in report.failures[0]


def test_checksum_file_is_current(capsys):
    script = _load_update_script()
    assert (ASSETS / CHECKSUM_FILE).read_text(encoding="utf-8") == script.checksum_text(ASSETS)
    assert script.main(["--check"]) == 0
    assert "up to date" in capsys.readouterr().out


def test_update_script_check_detects_stale_file(asset_copy, capsys):
    script = _load_update_script()
    (asset_copy / "smpl_humanoid.xml").write_text("<mujoco/>")
    assert script.main(["--check", "--assets", str(asset_copy)]) == 1
    assert script.main(["--assets", str(asset_copy)]) == 0
    assert script.main(["--check", "--assets", str(asset_copy)]) == 0
    assert check_assets(asset_copy) == []
