"""Validation of the training configs (given as flags or read from a checkpoint), naming the bad field.

:func:`validate_config` checks an :class:`~morph_warp.sim.env.EnvConfig`,
:class:`~morph_warp.rl.config.PPOConfig`, :class:`~morph_warp.prior.train.VAEConfig` or a whole
:class:`~morph_warp.pipeline.train.TrainConfig` (its own fields and its ``env``, ``ppo`` and
``vae``) and raises :class:`morph_warp.errors.InputError` with the field's command-line flag as
the path, e.g. ``--env.action-mode: must be 'residual' or 'absolute', got 'x'``. A config read
from a checkpoint can hold anything (another version, a hand-edited file), so types are checked
too: a bool is not accepted as a number, a float not as an integer.
"""

from __future__ import annotations

import math
import numbers

from morph_warp.errors import InputError

ACTION_MODES = ("residual", "absolute")
MAX_LOOKAHEAD_STEPS = 4
"""at most this many ``EnvConfig.lookahead_steps`` (each adds 72 observation columns for the SMPL humanoid)"""
MAX_LOOKAHEAD_FRAMES = 90
"""the farthest lookahead, policy frames (3 s at 30 Hz)"""


def _flag(prefix: str, name: str) -> str:
    return "--" + prefix + name.replace("_", "-")


class _Checker:
    """Checks the fields of one config object; ``prefix`` is its flag prefix (``"env."``...)."""

    def __init__(self, cfg, prefix: str):
        self.cfg, self.prefix = cfg, prefix

    def fail(self, name: str, problem: str):
        raise InputError(_flag(self.prefix, name), problem)

    def value(self, name: str):
        try:
            return getattr(self.cfg, name)
        except AttributeError:
            self.fail(name, "missing")

    def number(self, name: str, low: float | None = None, high: float | None = None, *,
               low_open: bool = False, optional: bool = False):
        """A finite real number (int or float, not bool) in [low, high] ((low, high] with ``low_open``)."""
        v = self.value(name)
        if v is None and optional:
            return None
        if isinstance(v, bool) or not isinstance(v, numbers.Real):
            self.fail(name, f"must be a number, got {v!r}")
        if not math.isfinite(float(v)):
            self.fail(name, f"must be finite, got {v!r}")
        if low is not None and (v <= low if low_open else v < low):
            self.fail(name, f"must be {'>' if low_open else '>='} {low:g}, got {v!r}")
        if high is not None and v > high:
            self.fail(name, f"must be <= {high:g}, got {v!r}")
        return float(v)

    def integer(self, name: str, low: int | None = None, *, optional: bool = False):
        """An integer (not bool) >= low."""
        v = self.value(name)
        if v is None and optional:
            return None
        if isinstance(v, bool) or not isinstance(v, numbers.Integral):
            self.fail(name, f"must be an integer, got {v!r}")
        if low is not None and v < low:
            self.fail(name, f"must be >= {low}, got {v!r}")
        return int(v)

    def boolean(self, name: str) -> bool:
        v = self.value(name)
        if not isinstance(v, bool):
            self.fail(name, f"must be true or false, got {v!r}")
        return v

    def choice(self, name: str, options) -> str:
        v = self.value(name)
        if not isinstance(v, str) or v not in options:
            quoted = [repr(o) for o in options]
            listed = " or ".join(quoted) if len(quoted) <= 2 else ", ".join(quoted[:-1]) + " or " + quoted[-1]
            self.fail(name, f"must be {listed}, got {v!r}")
        return v

    def widths(self, name: str) -> tuple[int, ...]:
        """A non-empty sequence of layer widths, each an integer >= 1."""
        v = self.value(name)
        if isinstance(v, (str, bytes)) or not isinstance(v, (tuple, list)) or not v:
            self.fail(name, f"must be one or more layer widths, got {v!r}")
        for w in v:
            if isinstance(w, bool) or not isinstance(w, numbers.Integral) or w < 1:
                self.fail(name, f"layer widths must be integers >= 1, got {w!r} in {tuple(v)!r}")
        return tuple(int(w) for w in v)


def validate_env_config(cfg, prefix: str = "env.") -> None:
    """Check an ``EnvConfig`` (fields as the ``--env.*`` flags). Raises InputError naming the field."""
    from morph_warp.kernels.imitation import OBSERVATION_VERSIONS
    from morph_warp.sim.pd_gains import PD_GAIN_TABLES
    from morph_warp.kernels.contact_slip import GATES as SLIP_GATES

    c = _Checker(cfg, prefix)
    c.integer("world_count", 1)
    physics_hz = c.number("physics_hz", 0, low_open=True)
    c.integer("substeps", 1)
    control_hz = c.number("control_hz", 0, low_open=True)
    ratio = physics_hz / control_hz
    if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-6:
        c.fail("physics_hz", f"must be a whole multiple of {_flag(prefix, 'control_hz')} ({control_hz:g}), got {physics_hz:g}")
    c.choice("action_mode", ACTION_MODES)
    c.number("action_scale", 0, low_open=True)
    c.number("max_mpjpe_m", 0, low_open=True)
    c.number("max_body_error_m", 0, low_open=True, optional=True)
    c.number("max_root_drift_m", 0, low_open=True, optional=True)
    c.number("max_body_speed", 0, low_open=True)
    c.number("max_body_angvel", 0, low_open=True)
    c.number("reset_max_hinge_rate", 0, low_open=True)
    for name in ("k_rot", "k_pos", "k_vel", "k_angvel"):
        c.number(name, 0)
    c.number("k_slip", 0)
    c.choice("slip_gate", tuple(SLIP_GATES))
    c.number("slip_stance_height_m", 0, low_open=True)
    for name in ("w_rot", "w_pos", "w_vel", "w_angvel", "w_energy", "w_slip"):
        c.number(name, 0)
    c.number("energy_clip_w", 0, low_open=True)
    c.integer("energy_grace_steps", 0)
    c.number("floor_height_m", -0.05, 0.05)
    c.number("contact_timeconst_s", 0, low_open=True)
    solimp = c.value("contact_solimp")
    if not isinstance(solimp, (tuple, list)) or not all(
            isinstance(v, numbers.Real) and not isinstance(v, bool) for v in solimp):
        c.fail("contact_solimp", f"must be numbers (dmin dmax width [midpoint power]) or empty, got {solimp!r}")
    if len(solimp):
        from morph_warp.sim.humanoid import solimp_vector

        try:
            solimp_vector(solimp)
        except ValueError as err:
            c.fail("contact_solimp", str(err).removeprefix("solimp "))
    c.number("toe_gain_scale", 0, low_open=True)
    steps = c.value("lookahead_steps")
    if not isinstance(steps, (tuple, list)) or not all(isinstance(v, numbers.Integral) and not isinstance(v, bool) for v in steps):
        c.fail("lookahead_steps", f"must be integers (policy frames ahead) or empty, got {steps!r}")
    if len(steps) > MAX_LOOKAHEAD_STEPS or any(not 2 <= v <= MAX_LOOKAHEAD_FRAMES for v in steps) or list(steps) != sorted(set(steps)):
        c.fail("lookahead_steps", f"must be at most {MAX_LOOKAHEAD_STEPS} increasing frames from 2 to {MAX_LOOKAHEAD_FRAMES}, got {list(steps)}")
    c.number("float_window_s", 0)
    if c.integer("observation_version", 1) not in OBSERVATION_VERSIONS:
        c.fail("observation_version", f"must be one of {', '.join(map(str, OBSERVATION_VERSIONS))}, got {cfg.observation_version}")
    c.choice("gains", tuple(sorted(PD_GAIN_TABLES)))
    for name in ("velocity_feedforward", "hard_negative", "ground_resets", "ground_reference", "random_start", "auto_reset",
                 "dense_mass_factor"):
        c.boolean(name)
    c.number("first_frame_share", 0, 1)
    c.integer("seed", 0)
    options = c.value("solver_options")
    if not isinstance(options, dict) or not all(isinstance(k, str) for k in options):
        c.fail("solver_options", f"must be a mapping of SolverMuJoCo keyword names to values, got {options!r}")


def validate_ppo_config(cfg, prefix: str = "ppo.") -> None:
    """Check a ``PPOConfig`` (fields as the ``--ppo.*`` flags). Raises InputError naming the field."""
    c = _Checker(cfg, prefix)
    c.number("learning_rate", 0, low_open=True)
    for name in ("steps_per_env", "epochs", "minibatches"):
        c.integer(name, 1)
    c.number("gamma", 0, 1)
    c.number("lam", 0, 1)
    c.number("clip", 0, low_open=True)
    c.number("value_coef", 0)
    c.number("max_grad_norm", 0, low_open=True)
    c.widths("actor_hidden")
    c.widths("critic_hidden")
    c.number("action_std", 0, low_open=True)
    c.number("desired_kl", 0, low_open=True, optional=True)
    c.boolean("normalize_obs")
    c.boolean("bf16")


def validate_vae_config(cfg, prefix: str = "vae.") -> None:
    """Check a ``VAEConfig`` (fields as the ``--vae.*`` flags). Raises InputError naming the field."""
    c = _Checker(cfg, prefix)
    c.integer("epochs", 0)
    c.integer("batch_size", 1)
    c.number("learning_rate", 0, low_open=True)
    c.number("beta", 0)
    c.integer("latent_dim", 1)
    c.widths("hidden")
    c.integer("min_steps", 0)


def validate_train_config(cfg) -> None:
    """Check a ``TrainConfig``'s own numeric fields, then its ``env``, ``ppo`` and ``vae``."""
    c = _Checker(cfg, "")
    c.integer("iterations", 0, optional=True)
    c.number("minutes", 0, low_open=True, optional=True)
    c.boolean("resume")
    c.boolean("tf32")
    c.integer("seed", 0)
    c.integer("eval_every", 0)
    c.integer("init_critic_iterations", 0)
    for name in ("checkpoint_every", "rerun_worlds", "rerun_steps"):
        c.integer(name, 1)
    c.number("w_prior", 0)
    c.number("fps", 0, low_open=True, optional=True)
    c.number("max_tilt_deg", 0, 180)
    weights = c.value("motion_weights")
    if not isinstance(weights, (tuple, list)):
        c.fail("motion_weights", f"must be a list of numbers, got {weights!r}")
    for w in weights:
        if isinstance(w, bool) or not isinstance(w, numbers.Real) or not (math.isfinite(float(w)) and w > 0):
            c.fail("motion_weights", f"weights must be finite numbers > 0, got {w!r}")  # one per file: no list
    if weights and len(weights) != len(c.value("motions")):
        c.fail("motion_weights", f"give one weight per --motions path: {len(c.value('motions'))} paths, {len(weights)} weights")
    validate_env_config(cfg.env)
    validate_ppo_config(cfg.ppo)
    validate_vae_config(cfg.vae)


def validate_config(cfg) -> None:
    """Check a config object, raising :class:`~morph_warp.errors.InputError` for the first bad field.

    Args:
        cfg: a ``TrainConfig`` (flags ``--seed``, ``--env.physics-hz``...), or an ``EnvConfig``,
            ``PPOConfig`` or ``VAEConfig`` alone (flags ``--env.*``, ``--ppo.*``, ``--vae.*``).

    Raises:
        InputError: ``path`` is the field's flag (``--env.action-mode``), ``problem`` says what is
            wrong and shows the value (``must be 'residual' or 'absolute', got 'x'``).
        TypeError: ``cfg`` is none of those configs.
    """
    from morph_warp.pipeline.train import TrainConfig
    from morph_warp.prior.train import VAEConfig
    from morph_warp.rl.config import PPOConfig
    from morph_warp.sim.env import EnvConfig

    if isinstance(cfg, TrainConfig):
        validate_train_config(cfg)
    elif isinstance(cfg, EnvConfig):
        validate_env_config(cfg)
    elif isinstance(cfg, PPOConfig):
        validate_ppo_config(cfg)
    elif isinstance(cfg, VAEConfig):
        validate_vae_config(cfg)
    else:
        raise TypeError(f"validate_config takes a TrainConfig, EnvConfig, PPOConfig or VAEConfig, got {type(cfg).__name__}")
