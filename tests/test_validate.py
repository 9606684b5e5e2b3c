"""validate_config: every bad field of EnvConfig / PPOConfig / VAEConfig / TrainConfig is named in a one-line InputError."""

import dataclasses

import pytest

from morph_warp.errors import InputError
from morph_warp.pipeline.config_dicts import config_from_dict, config_to_dict
from morph_warp.pipeline.train import TrainConfig
from morph_warp.pipeline.validate import validate_config
from morph_warp.prior.train import VAEConfig
from morph_warp.rl.config import PPOConfig
from morph_warp.sim.env import EnvConfig


def _with(cfg, **changes):
    """A copy of ``cfg`` with fields set directly (no ``__post_init__``: as a loaded or mutated config could be)."""
    out = dataclasses.replace(cfg)
    for k, v in changes.items():
        object.__setattr__(out, k, v)
    return out


def _error(cfg) -> InputError:
    with pytest.raises(InputError) as info:
        validate_config(cfg)
    assert "\n" not in str(info.value)
    return info.value


def test_defaults_and_the_other_choices_pass():
    for cfg in (EnvConfig(), PPOConfig(), VAEConfig(), TrainConfig(motions=("a.npy",), out="o")):
        validate_config(cfg)
    validate_config(EnvConfig(action_mode="absolute", gains="morph", physics_hz=120.0, control_hz=30.0, world_count=1))
    validate_config(PPOConfig(desired_kl=None))
    validate_config(VAEConfig(epochs=0, min_steps=0))


def test_the_issue_example_message():
    err = _error(EnvConfig(action_mode="x"))
    assert err.path == "--env.action-mode" and err.problem == "must be 'residual' or 'absolute', got 'x'"
    assert str(err) == "--env.action-mode: must be 'residual' or 'absolute', got 'x'"


ENV_CASES = [
    ("world_count", 0, "--env.world-count", "must be >= 1, got 0"),
    ("world_count", 2.0, "--env.world-count", "must be an integer, got 2.0"),
    ("world_count", True, "--env.world-count", "must be an integer, got True"),
    ("physics_hz", 0.0, "--env.physics-hz", "must be > 0, got 0.0"),
    ("physics_hz", float("nan"), "--env.physics-hz", "must be finite, got nan"),
    ("physics_hz", 45.0, "--env.physics-hz", "must be a whole multiple of --env.control-hz (30), got 45"),
    ("physics_hz", 15.0, "--env.physics-hz", "must be a whole multiple of --env.control-hz (30), got 15"),
    ("physics_hz", "60", "--env.physics-hz", "must be a number, got '60'"),
    ("control_hz", -30.0, "--env.control-hz", "must be > 0, got -30.0"),
    ("substeps", 0, "--env.substeps", "must be >= 1, got 0"),
    ("gains", "stiff", "--env.gains", "must be 'morph' or 'phc', got 'stiff'"),
    ("action_mode", None, "--env.action-mode", "must be 'residual' or 'absolute', got None"),
    ("action_scale", 0.0, "--env.action-scale", "must be > 0, got 0.0"),
    ("max_mpjpe_m", -0.5, "--env.max-mpjpe-m", "must be > 0, got -0.5"),
    ("max_body_error_m", 0.0, "--env.max-body-error-m", "must be > 0, got 0.0"),
    ("max_root_drift_m", -1.0, "--env.max-root-drift-m", "must be > 0, got -1.0"),
    ("k_pos", -1.0, "--env.k-pos", "must be >= 0, got -1.0"),
    ("w_energy", float("inf"), "--env.w-energy", "must be finite, got inf"),
    ("energy_clip_w", 0, "--env.energy-clip-w", "must be > 0, got 0"),
    ("energy_grace_steps", -1, "--env.energy-grace-steps", "must be >= 0, got -1"),
    ("floor_height_m", 0.1, "--env.floor-height-m", "must be <= 0.05, got 0.1"),
    ("hard_negative", 1, "--env.hard-negative", "must be true or false, got 1"),
    ("seed", -3, "--env.seed", "must be >= 0, got -3"),
    ("solver_options", [1], "--env.solver-options", "must be a mapping of SolverMuJoCo keyword names to values, got [1]"),
    ("w_slip", -0.2, "--env.w-slip", "must be >= 0, got -0.2"),
    ("k_slip", float("nan"), "--env.k-slip", "must be finite, got nan"),
    ("velocity_feedforward", "no", "--env.velocity-feedforward", "must be true or false, got 'no'"),
    ("first_frame_share", 1.2, "--env.first-frame-share", "must be <= 1, got 1.2"),
    ("slip_gate", "stance", "--env.slip-gate", "must be 'contact' or 'reference', got 'stance'"),
    ("slip_stance_height_m", 0.0, "--env.slip-stance-height-m", "must be > 0, got 0.0"),
    ("toe_gain_scale", 0.0, "--env.toe-gain-scale", "must be > 0, got 0.0"),
    ("contact_solimp", (0.9, 1.2, 0.001), "--env.contact-solimp",
     "needs 0 < dmin <= dmax < 1, got dmin 0.9, dmax 1.2"),
    ("contact_solimp", (0.9, 0.95), "--env.contact-solimp", "takes 3 or 5 values (dmin dmax width [midpoint power]), got 2"),
    ("contact_solimp", "0.9", "--env.contact-solimp",
     "must be numbers (dmin dmax width [midpoint power]) or empty, got '0.9'"),
    ("lookahead_steps", (1, 5), "--env.lookahead-steps", "must be at most 4 increasing frames from 2 to 90, got [1, 5]"),
    ("lookahead_steps", (15, 5), "--env.lookahead-steps", "must be at most 4 increasing frames from 2 to 90, got [15, 5]"),
    ("lookahead_steps", (5, 5), "--env.lookahead-steps", "must be at most 4 increasing frames from 2 to 90, got [5, 5]"),
    ("lookahead_steps", (2, 3, 4, 5, 6), "--env.lookahead-steps",
     "must be at most 4 increasing frames from 2 to 90, got [2, 3, 4, 5, 6]"),
    ("lookahead_steps", (5.0,), "--env.lookahead-steps", "must be integers (policy frames ahead) or empty, got (5.0,)"),
]

PPO_CASES = [
    ("learning_rate", 0.0, "--ppo.learning-rate", "must be > 0, got 0.0"),
    ("steps_per_env", 0, "--ppo.steps-per-env", "must be >= 1, got 0"),
    ("minibatches", 1.5, "--ppo.minibatches", "must be an integer, got 1.5"),
    ("gamma", 1.5, "--ppo.gamma", "must be <= 1, got 1.5"),
    ("lam", -0.1, "--ppo.lam", "must be >= 0, got -0.1"),
    ("clip", 0.0, "--ppo.clip", "must be > 0, got 0.0"),
    ("max_grad_norm", -1.0, "--ppo.max-grad-norm", "must be > 0, got -1.0"),
    ("actor_hidden", (), "--ppo.actor-hidden", "must be one or more layer widths, got ()"),
    ("critic_hidden", (64, 0), "--ppo.critic-hidden", "layer widths must be integers >= 1, got 0 in (64, 0)"),
    ("action_std", 0.0, "--ppo.action-std", "must be > 0, got 0.0"),
    ("desired_kl", -0.01, "--ppo.desired-kl", "must be > 0, got -0.01"),
    ("normalize_obs", "yes", "--ppo.normalize-obs", "must be true or false, got 'yes'"),
]

VAE_CASES = [
    ("epochs", -1, "--vae.epochs", "must be >= 0, got -1"),
    ("batch_size", 0, "--vae.batch-size", "must be >= 1, got 0"),
    ("learning_rate", -1e-3, "--vae.learning-rate", "must be > 0, got -0.001"),
    ("beta", -1.0, "--vae.beta", "must be >= 0, got -1.0"),
    ("latent_dim", 0, "--vae.latent-dim", "must be >= 1, got 0"),
    ("hidden", "512", "--vae.hidden", "must be one or more layer widths, got '512'"),
    ("min_steps", -5, "--vae.min-steps", "must be >= 0, got -5"),
]


@pytest.mark.parametrize("base, field, value, flag, problem",
                         [(EnvConfig, *c) for c in ENV_CASES] + [(PPOConfig, *c) for c in PPO_CASES]
                         + [(VAEConfig, *c) for c in VAE_CASES])
def test_a_bad_field_is_named_with_its_flag(base, field, value, flag, problem):
    err = _error(_with(base(), **{field: value}))
    assert (err.path, err.problem) == (flag, problem)


TRAIN_FIELDS_CHECKED_ELSEWHERE = ("motions", "out", "device", "init", "rerun", "format", "env", "ppo", "vae")
"""paths, names and the parts: the command line and the loaders check these"""


@pytest.mark.parametrize("base", [EnvConfig, PPOConfig, VAEConfig, TrainConfig])
def test_every_field_is_checked(base):
    """A value of no valid type in any field is refused and named: a new field without a check fails here."""
    cfg = base(motions=("a.npy",), out="o") if base is TrainConfig else base()
    prefix = {EnvConfig: "env.", PPOConfig: "ppo.", VAEConfig: "vae.", TrainConfig: ""}[base]
    fields = [f.name for f in dataclasses.fields(base) if not (base is TrainConfig and f.name in TRAIN_FIELDS_CHECKED_ELSEWHERE)]
    for name in fields:
        err = _error(_with(cfg, **{name: object()}))
        assert err.path == "--" + prefix + name.replace("_", "-"), name


@pytest.mark.parametrize("part, field, value, flag", [
    (None, "checkpoint_every", 0, "--checkpoint-every"),
    (None, "seed", -1, "--seed"),
    (None, "w_prior", -0.1, "--w-prior"),
    (None, "iterations", -1, "--iterations"),
    (None, "minutes", 0.0, "--minutes"),
    (None, "fps", 0.0, "--fps"),
    (None, "max_tilt_deg", 200.0, "--max-tilt-deg"),
    (None, "motion_weights", (0.0,), "--motion-weights"),
    (None, "motion_weights", (1.0, 2.0), "--motion-weights"),  # two weights for one path
    (None, "motion_weights", (True,), "--motion-weights"),
    ("env", "control_hz", 7.0, "--env.physics-hz"),
    ("ppo", "epochs", 0, "--ppo.epochs"),
    ("vae", "latent_dim", 0, "--vae.latent-dim"),
])
def test_a_train_config_checks_its_own_fields_and_its_parts(part, field, value, flag):
    cfg = TrainConfig(motions=("a.npy",), out="o")
    if part is None:
        cfg = _with(cfg, **{field: value})
    else:
        cfg = _with(cfg, **{part: _with(getattr(cfg, part), **{field: value})})
    assert _error(cfg).path == flag


def test_one_positive_weight_per_motion_path_passes():
    validate_config(TrainConfig(motions=("a.npy", "b.npy"), out="o", motion_weights=(8, 0.5)))


def test_a_config_read_back_from_a_checkpoint_dict_is_checked():
    saved = config_to_dict(TrainConfig(motions=("a.npy",), out="o"))
    saved["env"]["gains"] = "Morph"  # a hand-edited or foreign checkpoint
    cfg = config_from_dict(TrainConfig, saved)
    err = _error(cfg)
    assert str(err) == "--env.gains: must be 'morph' or 'phc', got 'Morph'"
    saved["env"]["gains"] = "morph"
    validate_config(config_from_dict(TrainConfig, saved))


def test_other_objects_are_refused():
    with pytest.raises(TypeError, match="got dict"):
        validate_config({"world_count": 1})
