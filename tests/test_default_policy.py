"""The bundled default policy (``assets/default_policy.pt``): it loads, fits the humanoid, its model card
states its training progress, and ``morph-warp refine IN OUT`` uses it when no ``--checkpoint`` is given."""

import json
import re

import numpy as np
import torch

from morph_warp.assets import asset_path
from morph_warp.cli.refine_cmd import DESCRIPTION
from morph_warp.pipeline.policy import DEFAULT_MODEL_CARD, bundled_checkpoint, load_policy

from _cli import run_cli
from _tiny import SAMPLE


def test_bundled_policy_loads_and_its_card_matches_it():
    path = bundled_checkpoint()
    assert path is not None and path.stat().st_size < 8 * 2**20  # keep the repository small
    policy = load_policy(path)
    assert policy.iteration > 0 and policy.env_steps > 0
    card = asset_path(DEFAULT_MODEL_CARD).read_text()
    assert f"{policy.iteration} PPO iterations" in card
    assert f"{policy.env_steps / 1e6:.1f} M env steps" in card
    # the simulation it was trained in, which refine uses: the card and refine's --help state it
    env = policy.env_config
    hz = env.physics_hz * env.substeps
    assert f"Contact time constant {env.contact_timeconst_s:g} s" in card
    assert f"{env.physics_hz:g} Hz × {env.substeps} substeps" in card and f"({hz:g} Hz solver steps" in card
    assert f"contact is {env.contact_timeconst_s:g} s at {hz:g} Hz solver steps" in " ".join(DESCRIPTION.split())
    # no path of a development machine inside the shipped file
    assert not re.search(rb"/(work|root|home|tmp)/|\.dev/", path.read_bytes())


def test_a_saved_config_keeps_the_env_it_was_trained_in(tmp_path):
    """Fields added after a checkpoint was written take the values of the env it trained in, not today's defaults:
    a policy file saved before ``observation_version`` and ``ground_reference`` existed (the bundled policy of
    2026-12-14 was one) sees observation version 1 and an ungrounded reference."""
    from morph_warp.sim.env import EnvConfig

    saved = torch.load(bundled_checkpoint(), map_location="cpu", weights_only=True)
    for field in ("observation_version", "ground_reference", "first_frame_share"):
        saved["config"]["env"].pop(field)
    old = tmp_path / "old_policy.pt"
    torch.save(saved, old)
    policy = load_policy(old)
    assert policy.env_config.observation_version == 1 and policy.env_config.ground_reference is False
    assert policy.env_config.first_frame_share == 0.0
    assert EnvConfig().observation_version == 2 and EnvConfig().ground_reference is True
    assert EnvConfig().first_frame_share == 0.25
    # the bundled file itself records the fields it was trained with
    current = load_policy(bundled_checkpoint())
    assert current.env_config.observation_version == 2 and current.env_config.ground_reference is True


def test_refine_without_checkpoint_uses_the_bundled_policy(tmp_path):
    out, report = tmp_path / "refined.npz", tmp_path / "report.json"
    code, stdout, stderr = run_cli("refine", SAMPLE, str(out), "--json", str(report))
    assert code == 0, stderr
    settings = json.loads(report.read_text())["settings"]
    assert str(bundled_checkpoint()) in json.dumps(settings)
    with np.load(out) as z:
        assert len(z.files) > 0
    assert "IFR" in stdout


def test_policy_actions_ignore_the_tf32_flag_and_restore_it():
    policy = load_policy(bundled_checkpoint())
    seen = []
    hook = policy.actor_critic.actor.register_forward_pre_hook(
        lambda module, args: seen.append(torch.backends.cuda.matmul.allow_tf32))
    before = torch.backends.cuda.matmul.allow_tf32
    torch.backends.cuda.matmul.allow_tf32 = True
    try:
        actions = policy.act(torch.zeros(3, policy.observation_size))
        assert torch.backends.cuda.matmul.allow_tf32 is True  # train's setting survives a refine in its process
    finally:
        torch.backends.cuda.matmul.allow_tf32 = before
        hook.remove()
    assert seen == [False] and actions.shape == (3, policy.action_size) and actions.dtype == torch.float32
