"""``benchmarks/sweep_and_refine.sh`` arms (``DRY=1``: the flags each arm gives ``morph-warp train``, nothing run).

The from-scratch arms name runs of benchmarks/RESULTS.md made under the defaults before 2026-12-24, so they pin those
(32-step rollouts, no first-frame starts); their checkpoint and evaluation cadence follows their rollout length."""

import os
import subprocess
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "sweep_and_refine.sh"


def _dry(tmp_path, *arms, **settings) -> subprocess.CompletedProcess:
    data = tmp_path / "data"
    for sub in ("mdm_dance", "mdm_text"):
        (data / sub).mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "DRY": "1", **settings}
    return subprocess.run(["bash", str(SCRIPT), str(data), str(tmp_path / "out"), *arms], env=env,
                          capture_output=True, text=True, timeout=60)


def test_arms_pin_their_rollout_and_space_checkpoints_by_it(tmp_path):
    done = _dry(tmp_path, "base", "kl10", "kl10s16f25", "init", "stiff3s16f25", "stiff4mm")
    assert done.returncode == 0, done.stderr
    flags = dict(line.split("=", 1) for line in done.stdout.splitlines())
    assert flags["base"].split() == ["--checkpoint-every", "40", "--eval-every", "50"]  # today's defaults: 16 steps
    from morph_warp.rl.config import PPOConfig

    assert PPOConfig().steps_per_env == 16  # the script's own copy of the default rollout
    kl10 = flags["kl10"].split()
    assert kl10[kl10.index("--ppo.steps-per-env") + 1] == "32" and kl10[kl10.index("--env.first-frame-share") + 1] == "0"
    assert kl10[-4:] == ["--checkpoint-every", "20", "--eval-every", "25"]
    assert flags["kl10s16f25"].endswith("--env.first-frame-share 0.25 --checkpoint-every 40 --eval-every 50")
    # an init arm runs its policy's 32-step rollout unless it names another
    assert flags["init"].endswith("--checkpoint-every 20 --eval-every 25")
    assert "--ppo.steps-per-env 16" in flags["stiff3s16f25"] and flags["stiff3s16f25"].endswith("--eval-every 50")
    assert "--env.substeps 4 --env.floor-height-m 0.004 --checkpoint-every 20" in flags["stiff4mm"]
    assert not (tmp_path / "out").exists()  # nothing generated or written


def test_eval_every_sets_every_arms_evaluation_period_only(tmp_path):
    done = _dry(tmp_path, "base", "kl10", EVAL_EVERY="100")
    assert done.returncode == 0, done.stderr
    flags = dict(line.split("=", 1) for line in done.stdout.splitlines())
    assert flags["base"].split() == ["--checkpoint-every", "40", "--eval-every", "100"]
    assert flags["kl10"].endswith("--checkpoint-every 20 --eval-every 100")


def test_warm_names_a_two_iteration_warm_up_at_the_runs_worlds(tmp_path):
    done = _dry(tmp_path, "base", WARM="1", WORLDS="16384", WORK=str(tmp_path / "work"))
    assert done.returncode == 0, done.stderr
    warm = [line for line in done.stdout.splitlines() if line.startswith("warm-up: ")]
    assert len(warm) == 1
    args = warm[0].split()[1:]
    assert args[:2] == ["morph-warp", "train"] and args[args.index("--worlds") + 1] == "16384"
    assert args[args.index("--iterations") + 1] == "2" and args[args.index("--out") + 1] == str(tmp_path / "work" / "warmup")
    assert not (tmp_path / "work").exists() and not (tmp_path / "out").exists()
    assert "warm-up" not in _dry(tmp_path, "base").stdout  # WARM is off by default


def test_an_unknown_arm_exits_2(tmp_path):
    done = _dry(tmp_path, "nope")
    assert done.returncode == 2 and "unknown arm 'nope'" in done.stderr
