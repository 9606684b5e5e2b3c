"""``morph-warp loop --rounds K --out DIR``: the Morph method's rounds of generation, refinement and fine-tuning."""

from __future__ import annotations

import argparse
import math

HELP = "run the Morph rounds: generate -> train the refiner -> refine + select -> fine-tune the generator"

DESCRIPTION = HELP + """.

Each round k writes DIR/round_k/: conditions.txt and samples.npz (the generator's samples),
refiner/ (morph-warp train's outputs; round k continues round k-1's checkpoint with --resume),
refined.npz + refine.json + humanml3d/ (refine and imitation selection of the samples; the
HumanML3D layout is what an external generator's own training script fine-tunes on),
heldout_before.npz/.json (the round's input generator on the held-out prompts, refined),
generator.pt (the built-in generator fine-tuned with the MSE objective on the selected motions
paired with their prompts), heldout_after.npz/.json (the fine-tuned generator on the held-out
prompts, refined by the same policy) and round.json (the round's row, written last). After each
round DIR/loop.json (every finished round) and DIR/loop.png (Penetrate, Float, Skate, PFC of the
held-out samples before and after refinement, MPJPE and IFR, per round) are rewritten, and a table
is printed at the end.

Without --generator the built-in generator is first pretrained on procedural clips with
artifacts into DIR/generator_pretrained.pt (--pretrain-clips, --pretrain-steps). External
generators: --generator-cmd "python sample.py --prompts {prompts} --out {out}" (no shell; see
morph_warp.generator.external) and, to fine-tune them each round, --finetune-cmd "python train.py
--data {data} --round {round}"; {round} in --generator-cmd names the weights to sample with.

Refiner flags: morph-warp train's settings are flags named as there (--w-prior, --checkpoint-every,
--env.<field>, --ppo.<field>, --vae.<field>; --worlds is --env.world-count); the loop sets the
motions, output, device, iterations, minutes, resume and seed itself. Given flags also override a
resumed checkpoint's configs. --resume continues DIR: finished
rounds are kept; an unfinished one keeps its samples and continues its refiner's training."""

# field paths of LoopConfig that get no flag (filled from the refiner flags, or derived from --seed)
EXCLUDED = ("train_overrides", "finetune.seed")
TRAIN_ALIASES = {"env.world_count": ["--worlds"]}
# TrainConfig fields the loop sets itself each round (the rest are refiner flags, named as in train)
TRAIN_SET_BY_LOOP = ("seed", "rerun_worlds", "rerun_steps", "env.seed", "env.auto_reset")


def _add_arguments(parser) -> None:
    from morph_warp.cli.config_args import add_dataclass_arguments
    from morph_warp.pipeline.loop import LoopConfig
    from morph_warp.pipeline.refine import BATCH_DEFAULT_TEXT
    from morph_warp.pipeline.train import RUN_FIELDS, WORLDS_DEFAULT_TEXT, TrainConfig

    loop_paths = add_dataclass_arguments(parser, LoopConfig, exclude=EXCLUDED, default_texts={"batch": BATCH_DEFAULT_TEXT})
    train_paths = add_dataclass_arguments(parser, TrainConfig, aliases=TRAIN_ALIASES,
                                          exclude=tuple(RUN_FIELDS) + TRAIN_SET_BY_LOOP,
                                          default_texts={"env.world_count": WORLDS_DEFAULT_TEXT})
    parser.set_defaults(loop_paths=loop_paths, train_paths=train_paths)


def add_parser(sub) -> None:
    from morph_warp.cli.config_args import defer_arguments

    p = sub.add_parser("loop", help=HELP, description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    defer_arguments(p, _add_arguments)  # the config classes import torch and Newton
    p.set_defaults(func=run)


def _num(v, digits: int = 2) -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{digits}f}"


def format_rounds(summary: dict) -> str:
    """The per-round table: the held-out samples' metrics (the generator's own, then after refinement),
    MPJPE (accepted clips) and IFR, for the round's input generator and its fine-tuned one."""
    from morph_warp.cli.table import format_table
    from morph_warp.pipeline.loop import TABLE_METRICS

    heads = (["round", "generator"] + [h for _, h in TABLE_METRICS] + [f"refined {h}" for _, h in TABLE_METRICS]
             + ["MPJPE mm", "IFR"])
    rows = []
    for r in summary["rounds"]:
        for label, key in (("input", "heldout_before"), ("fine-tuned", "heldout_after"), ("control", "heldout_control")):
            ev = r.get(key)
            if not ev:
                continue
            rows.append([str(r["round"]), label] + [_num(ev["generator"].get(k)) for k, _ in TABLE_METRICS]
                        + [_num(ev["refined"].get(k)) for k, _ in TABLE_METRICS]
                        + [_num(ev.get("mpjpe_mm"), 1), "-" if ev.get("ifr") is None else f"{100.0 * ev['ifr']:.1f}%"])
    n = len(summary.get("heldout_conditions", []))
    return (format_table(heads, rows) + f"\nheld-out prompts: {n}; metrics are means over them; 'refined' = the selected "
            "motions after refinement with the round's refiner; MPJPE over the accepted clips")


def run(args) -> int:
    from morph_warp.cli.config_args import overrides_from_args
    from morph_warp.errors import InputError
    from morph_warp.kernels.runtime import init_warp
    from morph_warp.pipeline.config_dicts import config_from_dict
    from morph_warp.pipeline.loop import LoopConfig, run_loop

    overrides = overrides_from_args(args, args.loop_paths)
    overrides["train_overrides"] = overrides_from_args(args, args.train_paths)
    try:
        cfg = config_from_dict(LoopConfig, None, overrides)
    except (TypeError, ValueError) as err:
        raise InputError(None, f"bad configuration: {err}") from None
    init_warp()  # no Warp banner or module-load lines between the progress lines
    summary = run_loop(cfg, log=lambda line: print(line, flush=True))
    print(format_rounds(summary))
    print(f"wrote {cfg.out}/loop.json, {cfg.out}/loop.png")
    return 0
