"""The benchmarks' ``--mass-factor`` flag: a policy whose env factorises the humanoid's mass matrix densely or by
MuJoCo Warp's sparse LDL (``EnvConfig.dense_mass_factor``), for side-by-side runs of one checkpoint."""

import dataclasses

CHOICES = ("checkpoint", "sparse", "dense")


def add_mass_factor_flag(parser) -> None:
    parser.add_argument("--mass-factor", choices=CHOICES, default="checkpoint",
                        help="the humanoid's mass matrix factorised as the checkpoint's env config says (the default), "
                             "by MuJoCo Warp's sparse LDL, or densely (EnvConfig.dense_mass_factor)")


def with_mass_factor(policy, dense: bool):
    """A copy of ``policy`` whose env config factorises the mass matrix densely (True) or by sparse LDL (False)."""
    return dataclasses.replace(policy, env_config=dataclasses.replace(policy.env_config, dense_mass_factor=bool(dense)))


def chosen_mass_factor(policy, choice: str):
    """``policy`` as ``--mass-factor choice`` asks: unchanged for "checkpoint", else :func:`with_mass_factor`."""
    if choice not in CHOICES:
        raise ValueError(f"mass factor must be one of {', '.join(CHOICES)}, got {choice!r}")
    return policy if choice == "checkpoint" else with_mass_factor(policy, choice == "dense")
