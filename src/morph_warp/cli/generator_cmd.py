"""``morph-warp generator pretrain|sample|finetune``: the built-in text-to-motion generator."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HELP = "the built-in text-to-motion generator: pretrain it, sample motions from prompts, fine-tune it on refined motions"

DESCRIPTION = HELP + """.

A small diffusion model (MDM-style x0 prediction, a 3-layer transformer, about 1.2 MB of weights)
over the 22 HumanML3D joints at 20 fps, 80 frames (4 s) per clip, conditioned on the prompt's
hashed words and word pairs (module morph_warp.generator). Pretrained on procedural clips with
generator-like artifacts, its samples float, sink, skate and jitter like a real generator's.

  pretrain  --out G.pt [--clips N --steps N --device D ...]        train one from scratch
  sample    G.pt OUT.npz (--prompts FILE | --count N) [--seed S]     one clip per prompt
  finetune  G.pt REFINED.npz... --out G2.pt [--finetune.epochs N]    stage 2: MSE on refined motions

For external generators fine-tune with their own scripts on `morph-warp refine ... --humanml3d DIR`."""


def _add_pretrain_arguments(parser) -> None:
    from morph_warp.cli.config_args import add_dataclass_arguments
    from morph_warp.generator.pretrain import PretrainConfig

    parser.set_defaults(config_paths=add_dataclass_arguments(parser, PretrainConfig))


def add_parser(sub) -> None:
    from morph_warp.cli.config_args import add_dataclass_arguments, defer_arguments
    from morph_warp.generator.finetune import FinetuneConfig

    p = sub.add_parser("generator", help=HELP, description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    actions = p.add_subparsers(dest="generator_command", metavar="ACTION", required=True)

    pre = actions.add_parser("pretrain", help="pretrain the built-in generator on procedural clips with artifacts",
                             description="Pretrain the built-in generator on --clips procedural clips (a random mix of "
                             "artifacts per clip) for --steps Adam steps; writes --out atomically and prints the "
                             "denoising MSE on held-out clips before and after.")
    defer_arguments(pre, _add_pretrain_arguments)  # the model config imports torch
    pre.set_defaults(func=run_pretrain)

    smp = actions.add_parser("sample", help="sample one motion per prompt",
                             description="Sample one clip per prompt with a generator file; writes OUT (.npz, our "
                             "format: Z-up joints with each clip's prompt as its condition) and prints mean metrics.")
    smp.add_argument("generator", metavar="G.pt", help="a generator file (morph-warp generator pretrain / finetune, or a loop round's generator.pt)")
    smp.add_argument("out", metavar="OUT.npz", help="where the samples go (written atomically)")
    src = smp.add_mutually_exclusive_group(required=True)
    src.add_argument("--prompts", metavar="FILE", help="prompts, one per line (blank lines and # comments skipped)")
    src.add_argument("--count", type=int, metavar="N", help="N procedural captions (of --prompt-seed) as prompts")
    smp.add_argument("--prompt-seed", type=int, default=12345, help="seed of the procedural captions of --count (default: 12345)")
    smp.add_argument("--seed", type=int, default=0, help="sampling seed: the same weights, prompts and seed give the same clips (default: 0)")
    smp.add_argument("--batch", type=int, default=256, help="clips denoised together (default: 256)")
    smp.add_argument("--device", default="cpu", help="torch device: cpu, cuda, cuda:N (default: cpu)")
    smp.add_argument("--humanml3d", metavar="DIR", default=None,
                     help="also write the samples in HumanML3D layout (DIR/new_joints/NAME.npy, DIR/texts/NAME.txt, DIR/all.txt)")
    smp.add_argument("--no-metrics", action="store_true", help="skip the mean Penetrate / Float / Skate / PFC of the samples")
    smp.set_defaults(func=run_sample)

    ft = actions.add_parser("finetune", help="fine-tune a generator on refined motions (MSE, paper lr 1e-5)",
                            description="Fine-tune a generator on motions paired with their conditions (each clip's "
                            "condition is the prompt it was generated for): refine outputs (.npz of morph-warp refine: "
                            "the selected motions) or any motion files with conditions. The objective is the "
                            "pretraining one, the denoising MSE, with Adam. Writes --out atomically.")
    ft.add_argument("generator", metavar="G.pt", help="the generator to fine-tune")
    ft.add_argument("motions", nargs="+", metavar="MOTIONS", help="refine outputs or motion files (directories are searched)")
    ft.add_argument("--out", required=True, metavar="G2.pt", help="the fine-tuned generator (written atomically)")
    ft.add_argument("--accepted-only", action="store_true",
                    help="from refine outputs take only the accepted (refined) clips; default: the selected motions, "
                         "as the paper (refined where accepted, else the input)")
    ft.add_argument("--device", default="cpu", help="torch device: cpu, cuda, cuda:N (default: cpu)")
    ft.set_defaults(config_paths=add_dataclass_arguments(ft, FinetuneConfig, prefix="finetune."), func=run_finetune)


def run_pretrain(args) -> int:
    from morph_warp.cli.config_args import overrides_from_args
    from morph_warp.errors import InputError
    from morph_warp.generator.pretrain import PretrainConfig, pretrain
    from morph_warp.pipeline.config_dicts import config_from_dict

    try:
        cfg = config_from_dict(PretrainConfig, None, overrides_from_args(args, args.config_paths))
    except (TypeError, ValueError) as err:
        raise InputError(None, f"bad configuration: {err}") from None
    pretrain(cfg, log=lambda line: print(line, flush=True))
    return 0


def _metrics_table(motions) -> str:
    from morph_warp.cli.common import progress
    from morph_warp.cli.table import format_table
    from morph_warp.metrics import metric_device, motion_metrics

    keys = (("penetrate_mm", "Penetrate mm"), ("float_mm", "Float mm"), ("skate_mm", "Skate mm"), ("pfc", "PFC"),
            ("jitter", "jitter"), ("bone_std_mm", "bone std mm"))
    rows = [motion_metrics(m, device=metric_device("cuda")) for m in progress(motions, len(motions), "metrics")]
    means = [sum(r[k] for r in rows) / len(rows) for k, _ in keys]
    return format_table(["mean over samples"] + [h for _, h in keys], [[f"{len(rows)} clips"] + means])


def run_sample(args) -> int:
    from morph_warp.errors import InputError
    from morph_warp.generator.builtin import BuiltinGenerator
    from morph_warp.generator.conditions import procedural_conditions, read_prompts
    from morph_warp.devices import check_torch_device
    from morph_warp.motion.formats import write_motions

    if Path(args.out).suffix.lower() != ".npz":
        raise InputError(args.out, "OUT must be a .npz file")
    if args.count is not None and args.count < 1:
        raise InputError("--count", f"must be >= 1, got {args.count}")
    for flag, v in (("--seed", args.seed), ("--prompt-seed", args.prompt_seed)):
        if v < 0:
            raise InputError(flag, f"must be >= 0, got {v}")
    if args.batch < 1:
        raise InputError("--batch", f"must be >= 1, got {args.batch}")
    check_torch_device(args.device)
    prompts = read_prompts(args.prompts) if args.prompts else procedural_conditions(args.count, args.prompt_seed)
    gen = BuiltinGenerator.load(args.generator, device=args.device)
    motions = gen.sample(prompts, seed=args.seed, batch=args.batch)
    if args.humanml3d is not None:
        from morph_warp.pipeline.refine_outputs import file_stems, write_humanml3d

        write_humanml3d(args.humanml3d, motions, file_stems(m.name for m in motions))
    write_motions(args.out, motions)
    if not args.no_metrics:
        print(_metrics_table(motions))
    print(f"wrote {len(motions)} clips ({gen.config.frames} frames at {gen.config.fps:g} fps) to {args.out}"
          + (f" and {args.humanml3d}" if args.humanml3d else ""))
    return 0


def _finetune_motions(paths, accepted_only: bool) -> list:
    from morph_warp.cli.common import expand_inputs
    from morph_warp.motion.formats import detect_format, read_motions
    from morph_warp.motion.formats.refined import read_refined

    motions = []
    for path in expand_inputs(paths):
        if detect_format(path) == "refined":
            clips = read_refined(path).clips
            motions += [c.refined_motion() for c in clips if c.accepted] if accepted_only else [
                c.selected_motion() for c in clips]
        else:
            motions += read_motions(path)
    return motions


def run_finetune(args) -> int:
    from morph_warp.cli.config_args import overrides_from_args
    from morph_warp.errors import InputError
    from morph_warp.generator.builtin import BuiltinGenerator
    from morph_warp.generator.finetune import FinetuneConfig, check, finetune
    from morph_warp.devices import check_torch_device
    from morph_warp.pipeline.config_dicts import config_from_dict

    cfg = config_from_dict(FinetuneConfig, None, overrides_from_args(args, args.config_paths).get("finetune"))
    check(cfg, "--finetune.")
    check_torch_device(args.device)
    if Path(args.out).is_dir():
        raise InputError(args.out, "is a directory; give the generator file to write (.pt)")
    gen = BuiltinGenerator.load(args.generator, device=args.device)
    motions = _finetune_motions(args.motions, args.accepted_only)
    if not motions:
        raise InputError(None, "no clips to fine-tune on (no accepted clips in the refine outputs?)")
    finetune(gen, motions, cfg, log=lambda line: print(line, flush=True))
    gen.save(args.out)
    print(f"wrote {args.out}", file=sys.stdout)
    return 0
