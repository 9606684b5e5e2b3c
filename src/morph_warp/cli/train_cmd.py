"""``morph-warp train``: stage 1, the PPO motion imitator with the Motion VAE prior."""

from __future__ import annotations

import argparse

HELP = "train the physics imitation policy (PPO + Motion VAE prior) on motion files"

DESCRIPTION = HELP + """.

Reads the motions (directories are searched), preprocesses them, trains the Motion VAE prior on
their pose changes, then trains the policy in --worlds parallel simulated worlds until --iterations
(in all) or --minutes (this run). One progress line per iteration. Writes DIR/checkpoint.pt every
--checkpoint-every iterations, on Ctrl-C and at the end (atomically; the previous one stays as
checkpoint.prev.pt), DIR/history.jsonl (one line per iteration), and at the end DIR/curves.png and
DIR/metrics.json. --resume continues from DIR/checkpoint.pt with its saved configs (flags given now
override them).

Config flags: every field of the environment, PPO and Motion VAE configs is a flag named
--env.<field>, --ppo.<field>, --vae.<field> (underscores as dashes, e.g. --env.k-pos,
--ppo.learning-rate, --vae.epochs); booleans also have --no-<flag>; 'none' clears an optional value,
and empties a list that defaults to empty (e.g. --env.contact-solimp none undoes an --init policy's).
--worlds is --env.world-count; the environment's seed is derived from --seed."""

# TrainConfig field paths -> extra option strings
ALIASES = {"env.world_count": ["--worlds"]}
# not flags: the env's seed is derived from --seed (and the resumed iteration); training always resets done worlds
EXCLUDED = ("env.seed", "env.auto_reset")


def _add_config_arguments(parser) -> None:
    from morph_warp.cli.config_args import add_dataclass_arguments
    from morph_warp.pipeline.train import WORLDS_DEFAULT_TEXT, TrainConfig

    parser.set_defaults(config_paths=add_dataclass_arguments(parser, TrainConfig, aliases=ALIASES, exclude=EXCLUDED,
                                                             default_texts={"env.world_count": WORLDS_DEFAULT_TEXT,
                                                                            "motion_weights": "1 for every path"}))


def add_parser(sub) -> None:
    from morph_warp.cli.config_args import defer_arguments

    p = sub.add_parser("train", help=HELP, description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    # the flags come from config classes whose modules import torch and Newton: add them when used
    defer_arguments(p, _add_config_arguments)
    p.set_defaults(func=run)


def run(args) -> int:
    from morph_warp.cli.config_args import overrides_from_args
    from morph_warp.kernels.runtime import init_warp
    from morph_warp.pipeline.train import resolve_config, train

    init_warp()  # no Warp banner or module-load lines between the progress lines
    overrides = overrides_from_args(args, args.config_paths)
    overrides.update(expand_weighted_motions(overrides["motions"], overrides.get("motion_weights")))
    cfg = resolve_config(overrides)
    result = train(cfg, log=lambda line: print(line, flush=True))
    if result["interrupted"]:
        print(f"morph-warp train: interrupted at iteration {result['iteration']}; checkpoint {result['checkpoint']}", flush=True)
        return 130
    return 0


def expand_weighted_motions(paths, weights=None) -> dict:
    """``{"motions": files}`` with each directory of ``paths`` expanded to its motion files, and with
    ``--motion-weights`` given (one per path) ``"motion_weights"``: each path's weight repeated for its files.
    InputError when the counts differ (the values are checked with the config: ``pipeline/validate.py``)."""
    from morph_warp.cli.common import expand_inputs
    from morph_warp.errors import InputError

    if not weights:
        return {"motions": [str(p) for p in expand_inputs(paths)]}
    if len(weights) != len(paths):
        raise InputError("--motion-weights", f"give one weight per --motions path: {len(paths)} paths, {len(weights)} weights")
    files, per_file = [], []
    for path, weight in zip(paths, weights):
        found = [str(p) for p in expand_inputs([path])]
        files += found
        per_file += [weight] * len(found)
    return {"motions": files, "motion_weights": per_file}
