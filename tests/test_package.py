"""Packaging: the console script, and a wheel built from the repository working outside it."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_help_is_instant_and_lists_only_built_commands():
    out = subprocess.run([sys.executable, "-m", "morph_warp", "--help"], capture_output=True, text=True, check=True)
    listed = out.stdout.split("COMMAND", 1)[1].split("options")[0]
    for command in ("eval", "train", "view", "refine"):
        assert command in listed
    code = "import sys, morph_warp.cli.main as m; m.build_parser(); print(sorted(k for k in sys.modules if k.split('.')[0] in ('warp','newton','torch')))"
    mods = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert mods == "[]", f"--help imports heavy modules: {mods}"


def test_wheel_works_outside_the_repository(tmp_path):
    src = tmp_path / "src"
    shutil.copytree(REPO, src, ignore=shutil.ignore_patterns(".git", ".venv", ".ci-venv", "build", "*.egg-info", "__pycache__", ".wparts", "benchmarks", "tests"))
    wheels = tmp_path / "wheels"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(wheels), str(src)],
        check=True, capture_output=True,
    )
    (wheel,) = wheels.glob("morph_warp-*.whl")
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)], check=True, capture_output=True)
    code = (
        "import morph_warp, morph_warp.kernels, morph_warp.motion.kinematics;"
        "from morph_warp.assets import asset_path;"
        "assert str(asset_path('x')).startswith(%r), asset_path('x');"
        "assert asset_path('smpl_neutral_skeleton.json').is_file();"
        "assert asset_path('smpl_humanoid.xml').is_file();"
        "assert asset_path('samples/run_in_circle_results.npy').is_file();"
        "from morph_warp.motion.skeleton import smpl_skeleton; assert smpl_skeleton().joint_count == 24;"
        "print('ok')" % str(target)
    )
    env = dict(os.environ, PYTHONPATH=str(target))
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"
