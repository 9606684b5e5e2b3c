"""The Morph method's rounds (``morph-warp loop``): generate -> train/continue the refiner -> refine and
select -> fine-tune the generator, each round starting from the previous round's weights.

Round k (``OUT/round_k/``, k = 1..K), with G the generator at the round's start (round 1: the
pretrained one; round k: round k-1's fine-tuned one) and H the held-out conditions (the same
prompts and sampling seed every round; procedural captions of their own seed that equal no
round's training prompt, or ``--heldout-prompts``):

1. ``conditions.txt``: the round's prompts (procedural captions of seed ``seed + 1000 k``, or
   ``--prompts``); ``samples.npz``: G's samples for them (our format, Z-up, with conditions).
2. ``refiner/``: ``pipeline.train.train`` on ``samples.npz``: round 1 from scratch (or from
   ``--refiner-init``), round k from a copy of round k-1's ``checkpoint.pt`` with ``--resume`` (its
   configs, with the refiner settings given to the loop (``train_overrides``: train's flags) over
   them; the Motion VAE prior is the checkpoint's, not retrained on the new samples, and the
   hard-negative weights start again at 1 since the clips are new), for ``--refiner-iterations``
   more iterations and/or ``--refiner-minutes``.
3. ``refined.npz`` + ``refine.json`` + ``humanml3d/``: refine + imitation selection of the samples
   with that policy (``pipeline.refine``); the HumanML3D layout is what an external generator's own
   training script fine-tunes on. ``heldout_before.npz`` + ``.json``: G's samples for H, refined by
   the same policy (simulated in the same batch).
4. Fine-tuning: the built-in generator is fine-tuned (``generator.finetune``, MSE, lr 1e-5) on the
   selected motions paired with their conditions and written to ``generator.pt``; an external one
   runs ``--finetune-cmd`` on ``humanml3d/``.
5. ``heldout_after.npz`` + ``.json``: the fine-tuned generator's samples for H, refined by the
   same policy.
6. ``round.json`` (written last): the round's row; then ``OUT/loop.json`` (every finished round)
   and ``OUT/loop.png`` are rewritten.

Metrics per round (means over the held-out clips): Penetrate, Float, Skate (mm), PFC, jitter, bone
std of the generator's own samples before refinement ("generator") and of the selected motions
after refinement ("refined"); MPJPE (mm) between the input and its refined motion over the
accepted clips; IFR. Row ``before`` is G's (the round's input generator), row ``after`` the
fine-tuned one's: the Morph paper's claim is after < before on Penetrate, Float and Skate, and a
lower IFR after.

Resuming (``resume``): finished rounds (their ``round.json``) are kept; an unfinished round keeps
its ``samples.npz`` and continues its refiner's training to the same iteration target (with only
``--refiner-minutes``, it trains that long again), then redoes steps 3-6.
"""

from __future__ import annotations

import copy
import json
import math
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from morph_warp.errors import InputError
from morph_warp.pipeline.retry import DEFAULT_RETRIES, DEFAULT_RETRY_MODE, check_retry_mode
from morph_warp.generator.finetune import FinetuneConfig

LOOP_JSON = "loop.json"
LOOP_PNG = "loop.png"
ROUND_JSON = "round.json"
PRETRAINED_NAME = "generator_pretrained.pt"
FINETUNE_SETS = ("selected", "accepted")
# metrics of the per-round table and plot (refine.METRIC_KEYS order)
TABLE_METRICS = (("penetrate_mm", "Penetrate mm"), ("float_mm", "Float mm"), ("skate_mm", "Skate mm"), ("pfc", "PFC"))
# seed offsets: round k's prompts and samples, the held-out prompts and samples
_ROUND_SEED = 1000
_HELDOUT_SEED = 999_000


@dataclass
class LoopConfig:
    """Settings of ``morph-warp loop``."""

    out: str = field(metadata={"metavar": "DIR"})
    """output directory: OUT/round_k/ per round, OUT/loop.json, OUT/loop.png"""
    rounds: int = 3
    """rounds K (generate -> refiner -> refine + select -> fine-tune)"""
    samples: int = 512
    """generated clips per round (the refiner's training set and the fine-tuning set)"""
    heldout: int = 128
    """held-out conditions whose samples are measured before and after each round's fine-tuning"""
    generator: str | None = field(default=None, metadata={"metavar": "FILE.pt"})
    """built-in generator to start from (morph-warp generator pretrain); default: pretrain one into OUT/generator_pretrained.pt"""
    generator_cmd: str | None = field(default=None, metadata={"metavar": "TEMPLATE"})
    """external generator instead of the built-in one: a command template with {prompts} {out} and optionally {count} {seed} {round} (module morph_warp.generator.external)"""
    finetune_cmd: str | None = field(default=None, metadata={"metavar": "TEMPLATE"})
    """with --generator-cmd: the external generator's fine-tuning command, run after each round with {data} (the round's HumanML3D folder of selected motions) and {round}, optionally {prompts}"""
    generator_fps: float | None = None
    """frame rate of the external generator's files, overriding theirs (HumanML3D/MDM files carry none: 20 is assumed)"""
    command_timeout: float | None = None
    """seconds an external command may run (default: no limit)"""
    prompts: str | None = field(default=None, metadata={"metavar": "FILE"})
    """training prompts, one per line (cycled to --samples); default: procedural captions, new ones each round"""
    heldout_prompts: str | None = field(default=None, metadata={"metavar": "FILE"})
    """held-out prompts, one per line (the first --heldout); default: procedural captions of another seed, none equal to a training prompt"""
    refiner_init: str | None = field(default=None, metadata={"metavar": "CHECKPOINT.pt"})
    """start round 1's refiner from this morph-warp train checkpoint (e.g. a policy trained on a GPU) instead of from scratch;
    an exported policy (the bundled one) starts a new run from its actor (train --init)"""
    refiner_iterations: int | None = 200
    """PPO iterations of refiner training per round (0 with --refiner-init: use it as is; none: only --refiner-minutes)"""
    refiner_minutes: float | None = None
    """at most this many minutes of refiner training per round (with --refiner-iterations: whichever ends first)"""
    finetune_set: str = "selected"
    """what the generator is fine-tuned on: selected (the paper: refined motion where accepted, else the input) or accepted (only the accepted refined motions)"""
    tau: float = 0.5
    """imitation selection threshold: MPJPE between input and refined motion, metres"""
    retries: int = DEFAULT_RETRIES
    """refine each rejected clip up to this many more times, moved along the floor, keeping the first try accepted (as morph-warp refine --retries)"""
    retry_mode: str = DEFAULT_RETRY_MODE
    """how the tries run, as morph-warp refine --retry-mode: sequential (after the first pass) or parallel (beside it, in its batches)"""
    control: bool = False
    """built-in generator only: each round also fine-tunes a copy of its input generator on the same samples unrefined (self-training without the refiner) and measures it on the held-out prompts with the same refiner (round_k/generator_control.pt, heldout_control.npz/.json; the row's heldout_control), which tells what the refinement adds to fine-tuning on one's own samples"""
    batch: int | None = None
    """clips refined in parallel worlds; none: the device's default (pipeline.refine.default_batch)"""
    sample_batch: int = 256
    """clips the built-in generator denoises together"""
    pretrain_clips: int = 2000
    """without --generator: procedural clips of the built-in generator's pretraining set"""
    pretrain_steps: int = 2000
    """without --generator: pretraining optimiser steps"""
    device: str = "cpu"
    """device of the generator, the simulation and the learning: cpu, cuda, cuda:N"""
    seed: int = 0
    """seeds the prompts, the generator's sampling and fine-tuning, pretraining and the refiner"""
    resume: bool = False
    """continue a loop in OUT: keep its finished rounds, redo an unfinished one from its samples and refiner"""
    finetune: FinetuneConfig = field(default_factory=FinetuneConfig)
    train_overrides: dict = field(default_factory=dict)
    """refiner settings over the defaults (or over the resumed checkpoint's): {"env": {...}, "ppo": {...}, "vae": {...}}"""


# ------------------------------------------------------------------------------------------ checks


def check(cfg: LoopConfig) -> None:
    """InputError naming the flag of the first unusable setting (before anything is written)."""
    from morph_warp.devices import check_device
    from morph_warp.generator.finetune import check as check_finetune

    for name, low in (("rounds", 1), ("samples", 1), ("heldout", 1), ("batch", 1), ("sample_batch", 1),
                      ("pretrain_clips", 2), ("pretrain_steps", 1), ("retries", 0)):
        if getattr(cfg, name) is not None and getattr(cfg, name) < low:
            raise InputError("--" + name.replace("_", "-"), f"must be >= {low}, got {getattr(cfg, name)}")
    if cfg.seed < 0:
        raise InputError("--seed", f"must be >= 0, got {cfg.seed}")
    if not (math.isfinite(cfg.tau) and cfg.tau >= 0):
        raise InputError("--tau", f"must be a number >= 0, got {cfg.tau}")
    if cfg.control and cfg.generator_cmd is not None:
        raise InputError("--control", "needs the built-in generator (an external one is fine-tuned by its own command)")
    check_retry_mode(cfg.retry_mode)
    if cfg.finetune_set not in FINETUNE_SETS:
        raise InputError("--finetune-set", f"expected {' or '.join(FINETUNE_SETS)}, got {cfg.finetune_set!r}")
    if cfg.refiner_iterations is None and cfg.refiner_minutes is None:
        raise InputError("--refiner-iterations", "give --refiner-iterations N and/or --refiner-minutes M")
    if cfg.refiner_iterations is not None and cfg.refiner_iterations < 0:
        raise InputError("--refiner-iterations", f"must be >= 0, got {cfg.refiner_iterations}")
    if cfg.refiner_iterations == 0 and cfg.refiner_init is None:
        raise InputError("--refiner-iterations", "0 (no training) needs --refiner-init")
    if cfg.refiner_minutes is not None and not cfg.refiner_minutes > 0:
        raise InputError("--refiner-minutes", f"must be > 0, got {cfg.refiner_minutes}")
    if cfg.refiner_init is not None and not Path(cfg.refiner_init).is_file():
        raise InputError(cfg.refiner_init, "no such refiner checkpoint")
    check_finetune(cfg.finetune, "--finetune.")
    if cfg.generator is not None and cfg.generator_cmd is not None:
        raise InputError("--generator-cmd", "give either --generator (built-in) or --generator-cmd (external)")
    if cfg.finetune_cmd is not None and cfg.generator_cmd is None:
        raise InputError("--finetune-cmd", "needs --generator-cmd")
    if cfg.generator is not None and not Path(cfg.generator).is_file():
        raise InputError(cfg.generator, "no such generator file")
    if cfg.generator_cmd is not None:
        from morph_warp.generator.external import SAMPLE_FIELDS, SAMPLE_REQUIRED, template_fields

        template_fields(cfg.generator_cmd, "--generator-cmd", SAMPLE_FIELDS, SAMPLE_REQUIRED)
    if cfg.finetune_cmd is not None:
        from morph_warp.generator.external import FINETUNE_FIELDS, FINETUNE_REQUIRED, template_fields

        template_fields(cfg.finetune_cmd, "--finetune-cmd", FINETUNE_FIELDS, FINETUNE_REQUIRED)
    for flag, value in (("--generator-fps", cfg.generator_fps), ("--command-timeout", cfg.command_timeout)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise InputError(flag, f"must be > 0, got {value}")
    out = Path(cfg.out)
    if out.exists() and not out.is_dir():
        raise InputError(out, "--out exists and is not a directory")
    if not cfg.resume and out.is_dir() and ((out / LOOP_JSON).exists() or any(out.glob("round_*"))):
        raise InputError(out, "holds a loop already: pass --resume to continue it, or choose another --out")
    check_device(cfg.device)


# ------------------------------------------------------------------------------------- conditions


def round_conditions(cfg: LoopConfig, k: int) -> list[str]:
    """The prompts of round k (``--prompts`` cycled to ``samples``, or procedural captions of seed seed + 1000 k)."""
    from morph_warp.generator.conditions import procedural_conditions, read_prompts

    if cfg.prompts is not None:
        prompts = read_prompts(cfg.prompts)
        return [prompts[i % len(prompts)] for i in range(cfg.samples)]
    return procedural_conditions(cfg.samples, cfg.seed + _ROUND_SEED * k)


def heldout_conditions(cfg: LoopConfig) -> list[str]:
    """The held-out prompts (``--heldout-prompts``, or procedural captions of their own seed that equal
    no training prompt of any round)."""
    from morph_warp.generator.conditions import procedural_conditions, read_prompts

    if cfg.heldout_prompts is not None:
        return read_prompts(cfg.heldout_prompts)[: cfg.heldout]
    used = {c for k in range(1, cfg.rounds + 1) for c in round_conditions(cfg, k)}
    return procedural_conditions(cfg.heldout, cfg.seed + _HELDOUT_SEED, exclude=used)


# -------------------------------------------------------------------------------------- generators


def _initial_builtin(cfg: LoopConfig, log):
    from morph_warp.generator.builtin import BuiltinGenerator

    if cfg.generator is not None:
        return BuiltinGenerator.load(cfg.generator, device=cfg.device), Path(cfg.generator)
    path = Path(cfg.out) / PRETRAINED_NAME
    if path.is_file():
        log(f"using the pretrained generator {path}")
        return BuiltinGenerator.load(path, device=cfg.device), path
    from morph_warp.generator.pretrain import PretrainConfig, pretrain

    pcfg = PretrainConfig(out=str(path), clips=cfg.pretrain_clips, holdout=min(64, cfg.pretrain_clips // 4 or 1),
                          seed=cfg.seed, steps=cfg.pretrain_steps, device=cfg.device)
    log(f"pretraining the built-in generator ({pcfg.clips} procedural clips, {pcfg.steps} steps) into {path}")
    gen, _ = pretrain(pcfg, log=log)
    return gen, path


def _command_generator(cfg: LoopConfig, generator_round: int, workdir: Path):
    from morph_warp.generator.external import CommandGenerator

    return CommandGenerator(cfg.generator_cmd, fps=cfg.generator_fps, timeout=cfg.command_timeout, workdir=workdir,
                            round=generator_round)


def _sample(generator, conditions, seed: int, prefix: str, cfg: LoopConfig) -> list:
    if getattr(generator, "name", "") == "builtin":
        return generator.sample(conditions, seed=seed, batch=cfg.sample_batch, name_prefix=prefix)
    return generator.sample(conditions, seed=seed, name_prefix=prefix)


# --------------------------------------------------------------------------------------- refiner


def _copy_atomic(src: Path, dst: Path) -> None:
    from morph_warp.atomic import atomic_path

    with atomic_path(dst) as tmp:
        shutil.copyfile(src, tmp)


def _checkpoint_iteration(path: Path) -> tuple[int, bool]:
    """(iteration, resumable) of a refiner checkpoint; an exported policy has no optimiser state to resume."""
    from morph_warp.pipeline.checkpoint import load_checkpoint

    try:
        data = load_checkpoint(path)
    except (OSError, ValueError) as err:
        raise InputError(path, f"unreadable refiner checkpoint: {str(err).splitlines()[0]}") from None
    return int(data.get("iteration", 0)), "optimizer" in data.get("runner", {}).get("ppo", {})


def train_refiner(cfg: LoopConfig, k: int, round_dir: Path, samples_path: Path, log) -> dict:
    """Step 2 of round k (module docstring); returns the refiner record of the round's row."""
    from morph_warp.pipeline.checkpoint import CHECKPOINT_NAME, load_latest
    from morph_warp.pipeline.train import resolve_config, train

    out = round_dir / "refiner"
    ckpt = out / CHECKPOINT_NAME
    prev = Path(cfg.refiner_init) if k == 1 and cfg.refiner_init else (
        Path(cfg.out) / f"round_{k - 1}" / "refiner" / CHECKPOINT_NAME if k > 1 else None)
    start_iteration, resumable = _checkpoint_iteration(prev) if prev is not None else (0, False)
    # an exported policy cannot be resumed: training starts a new run from its actor, counting from 0
    init = str(prev) if prev is not None and not resumable and cfg.refiner_iterations != 0 else None
    if init is not None:
        start_iteration = 0
    target = None if cfg.refiner_iterations is None else start_iteration + cfg.refiner_iterations
    started = time.perf_counter()
    if not ckpt.exists() and prev is not None and init is None:
        out.mkdir(parents=True, exist_ok=True)
        _copy_atomic(prev, ckpt)
    if ckpt.exists():
        current = int(load_latest(out)[0].get("iteration", 0))
        if target is not None and current >= target:
            log(f"round {k}: refiner at iteration {current} (target {target}): no training")
            return {"checkpoint": str(ckpt), "start_iteration": start_iteration, "iteration": current,
                    "trained": False, "seconds": time.perf_counter() - started, "metrics": None}
    overrides = copy.deepcopy(cfg.train_overrides)
    overrides.update({"motions": [str(samples_path)], "out": str(out), "device": cfg.device, "iterations": target,
                      "minutes": cfg.refiner_minutes, "resume": ckpt.exists(), "init": None if ckpt.exists() else init,
                      "seed": cfg.seed})
    tcfg = resolve_config(overrides)
    log(f"round {k}: training the refiner from iteration {start_iteration}"
        + (f" to {target}" if target is not None else "") + (f" (at most {cfg.refiner_minutes:g} min)" if cfg.refiner_minutes else ""))
    result = train(tcfg, log=log)
    if result["interrupted"]:
        raise KeyboardInterrupt
    metrics = result.get("metrics") or {}
    return {"checkpoint": str(ckpt), "start_iteration": start_iteration, "iteration": int(result["iteration"]),
            "trained": True, "seconds": time.perf_counter() - started,
            "metrics": {k2: metrics.get(k2) for k2 in ("mean_last_10", "wall_s_this_run", "iterations_this_run", "worlds")}}


# ---------------------------------------------------------------------------------------- refine


def _refine(cfg: LoopConfig, policy, motions, log, what: str):
    from tqdm import tqdm

    from morph_warp.pipeline.retry import refine_with_retries

    bar = tqdm(total=len(motions), desc=f"refining {what}", unit="clip", file=sys.stderr, leave=False,
               disable=len(motions) < 8)

    def progress(stage: str, count: int) -> None:
        if stage == "simulate":
            bar.update(count)

    try:
        result = refine_with_retries(motions, policy, retries=cfg.retries, seed=cfg.seed, device=cfg.device,
                                     batch=cfg.batch, tau_m=cfg.tau, progress=progress, mode=cfg.retry_mode)
    finally:
        bar.close()
    s = result.summary()
    log(f"refined {what}: {s['accepted']}/{s['clips']} accepted, IFR {100.0 * s['ifr']:.1f}%, "
        f"{result.timings['total_s']:.1f} s")
    return result


def _part(result, start: int, stop: int):
    """The clips [start, stop) of a RefineResult as a RefineResult of their own (its simulated seconds those of its
    kept simulations: the whole run's count over every retry, ``stats["simulated_motion_s"]``, is not split)."""
    import dataclasses

    stats = {k: v for k, v in result.stats.items() if k != "simulated_motion_s"}
    if "placement_verdicts" in stats:  # per clip (parallel tries)
        stats["placement_verdicts"] = stats["placement_verdicts"][start:stop]
    return dataclasses.replace(result, clips=result.clips[start:stop], inputs=result.inputs[start:stop],
                               simulated=result.simulated[start:stop], stats=stats)


def evaluation(result) -> dict:
    """The round-row record of refined held-out samples: generator metrics (before refinement),
    refined metrics (selected motions), MPJPE over accepted / all clips, IFR, counts."""
    s = result.summary()
    return {"generator": s["before"], "refined": s["after"], "mpjpe_mm": s["mpjpe_mm_accepted"],
            "mpjpe_mm_all": s["mpjpe_mm_all"], "ifr": s["ifr"], "clips": s["clips"], "accepted": s["accepted"],
            "failed": s["failed"]}


def _write_refined(result, path: Path, json_path: Path, humanml3d: Path | None = None) -> None:
    from morph_warp.pipeline.refine_outputs import write_outputs

    write_outputs(result, path, json_path=json_path, humanml3d=humanml3d)


# --------------------------------------------------------------------------------------- outputs


def _json_safe(value):
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def write_json(path: Path, data) -> None:
    from morph_warp.atomic import write_text_atomic

    write_text_atomic(path, json.dumps(_json_safe(data), indent=2, allow_nan=False) + "\n")


def _end_of_round(row: dict) -> dict | None:
    """The held-out evaluation of a round's output generator (fine-tuned; the input one if unchanged)."""
    return row.get("heldout_after") or row.get("heldout_before")


def series(rows: list[dict]) -> dict:
    """Per-round curves of the plot, each ``(xs, ys)`` with x the round.

    Returns ``{"generator": {metric: ...}, "refined": {metric: ...}, "control": {metric: ...},
    "mpjpe_mm": {"accepted", "all"}, "ifr": {"before", "after", "control"}}``: "generator" is the held-out samples' own metrics of the generator
    at the end of each round (x = 0: the initial generator), "refined" those samples after refinement
    with the round's refiner, MPJPE the refinement's (over the accepted clips and over all), and IFR
    of refining the round's input generator ("before") and its fine-tuned one ("after"); "control" the
    held-out samples of the ``--control`` generator (empty without it).
    """
    out = {"generator": {}, "refined": {}, "control": {}}
    for key, _ in TABLE_METRICS:
        pts = [(0, rows[0]["heldout_before"]["generator"].get(key))] if rows and rows[0].get("heldout_before") else []
        pts += [(r["round"], _end_of_round(r)["generator"].get(key)) for r in rows if _end_of_round(r)]
        out["generator"][key] = ([p[0] for p in pts], [p[1] for p in pts])
        pts = [(r["round"], _end_of_round(r)["refined"].get(key)) for r in rows if _end_of_round(r)]
        out["refined"][key] = ([p[0] for p in pts], [p[1] for p in pts])
        pts = [(r["round"], r["heldout_control"]["generator"].get(key)) for r in rows if r.get("heldout_control")]
        out["control"][key] = ([p[0] for p in pts], [p[1] for p in pts])
    for name, field_name in (("accepted", "mpjpe_mm"), ("all", "mpjpe_mm_all")):
        pts = [(r["round"], _end_of_round(r).get(field_name)) for r in rows if _end_of_round(r)]
        out.setdefault("mpjpe_mm", {})[name] = ([p[0] for p in pts], [p[1] for p in pts])
    for name in ("before", "after", "control"):
        pts = [(r["round"], r[f"heldout_{name}"].get("ifr")) for r in rows if r.get(f"heldout_{name}")]
        out.setdefault("ifr", {})[name] = ([p[0] for p in pts], [p[1] for p in pts])
    return out


def plot_rounds(rows: list[dict], path) -> Path:
    """The per-round PNG (1500 x 800): Penetrate, Float, Skate, PFC of the held-out samples (the
    generator's own, and after refinement), MPJPE and IFR of their refinement, against the round."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    from morph_warp.atomic import atomic_path

    data = series(rows)
    fig = Figure(figsize=(15, 8), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 3).ravel()

    def draw(ax, xs, ys, label, style):
        pts = [(x, y) for x, y in zip(xs, ys) if y is not None and math.isfinite(y)]
        if pts:
            ax.plot([p[0] for p in pts], [p[1] for p in pts], style, label=label)

    for ax, (key, title) in zip(axes, TABLE_METRICS):
        draw(ax, *data["generator"][key], "generator's samples (round 0: initial)", "o-")
        draw(ax, *data["refined"][key], "after refinement (round's refiner)", "s--")
        draw(ax, *data["control"][key], "control: fine-tuned on unrefined samples", "^:")
        ax.set_title(f"{title}, held-out prompts, end of round", fontsize="medium")
    draw(axes[4], *data["mpjpe_mm"]["accepted"], "accepted clips", "o-")
    draw(axes[4], *data["mpjpe_mm"]["all"], "all clips", "s--")
    axes[4].set_title("MPJPE mm, input vs refined (end-of-round generator)", fontsize="medium")
    draw(axes[5], *data["ifr"]["before"], "round's input generator", "s--")
    draw(axes[5], *data["ifr"]["after"], "fine-tuned generator", "o-")
    draw(axes[5], *data["ifr"]["control"], "control (fine-tuned on unrefined samples)", "^:")
    axes[5].set_title("IFR (share of held-out clips rejected)", fontsize="medium")
    for ax in axes:
        ax.set_xlabel("round")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize="small")
    fig.suptitle(f"morph-warp loop: {len(rows)} round(s)")
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return path


def _config_record(cfg: LoopConfig) -> dict:
    from morph_warp.pipeline.config_dicts import config_to_dict

    return config_to_dict(cfg)


def finished_rounds(out: Path, rounds: int) -> list[dict]:
    """The rows of rounds 1, 2, ... whose ``round.json`` exists, up to the first missing one."""
    rows = []
    for k in range(1, rounds + 1):
        p = out / f"round_{k}" / ROUND_JSON
        if not p.is_file():
            break
        try:
            rows.append(json.loads(p.read_text()))
        except (OSError, json.JSONDecodeError):
            break
    return rows


# ------------------------------------------------------------------------------------------ rounds


class _Generators:
    """The generator as the rounds go: the built-in one (and its file) or an external command at a round's weights."""

    def __init__(self, cfg: LoopConfig, log):
        self.cfg = cfg
        self.builtin = cfg.generator_cmd is None
        self.model, self.path, self.round = None, None, 0  # round: the {round} of an external generator's weights
        if self.builtin:
            self.model, self.path = _initial_builtin(cfg, log)
        self.initial = str(self.path) if self.builtin else cfg.generator_cmd

    def resume_after(self, row: dict) -> None:
        """Continue from a finished round's output generator."""
        if self.builtin:
            from morph_warp.generator.builtin import BuiltinGenerator

            self.path = Path(row["generator_out"])
            self.model = BuiltinGenerator.load(self.path, device=self.cfg.device)
        elif row.get("generator_round") is not None:
            self.round = int(row["generator_round"])

    def current(self, workdir: Path):
        return self.model if self.builtin else _command_generator(self.cfg, self.round, workdir)

    def label(self) -> str:
        return str(self.path) if self.builtin else f"{self.cfg.generator_cmd} (round {self.round})"

    def finetune(self, k: int, rd: Path, pairs: list, log) -> dict | None:
        """Step 4 of round k: fine-tune on ``pairs`` (built-in, written to rd/generator.pt) or run
        ``--finetune-cmd`` on rd/humanml3d (external). Returns the fine-tuning record, or None when
        the generator cannot be fine-tuned (external without ``--finetune-cmd``)."""
        cfg = self.cfg
        if self.builtin:
            if not pairs:
                log(f"round {k}: no accepted clips to fine-tune on; the generator is unchanged")
            self.model, record = _finetuned_copy(cfg, k, self.model, pairs, rd / "generator.pt", log)
            self.path = rd / "generator.pt"
            return record
        if cfg.finetune_cmd is None:
            return None
        from morph_warp.generator.external import run_finetune_command

        argv = run_finetune_command(cfg.finetune_cmd, rd / "humanml3d", k, prompts=rd / "conditions.txt",
                                    timeout=cfg.command_timeout)
        self.round = k
        return {"stage": "finetune", "command": argv, "clips": len(pairs)}


def _round_samples(cfg: LoopConfig, k: int, rd: Path, generator, log) -> tuple[list, Path]:
    """Step 1 of round k: the round's prompts and the generator's samples (kept from an earlier run
    on resume when they were made for the same prompts)."""
    from morph_warp.generator.conditions import write_prompts
    from morph_warp.motion.formats import read_motions, write_motions

    conditions = round_conditions(cfg, k)
    write_prompts(rd / "conditions.txt", conditions)
    path = rd / "samples.npz"
    samples = read_motions(path) if cfg.resume and path.is_file() else None
    if samples is not None and [m.condition for m in samples] == conditions:
        log(f"round {k}: {len(samples)} samples from {path}")
        return samples, path
    samples = _sample(generator, conditions, cfg.seed + k, f"r{k}_", cfg)
    write_motions(path, samples)
    log(f"round {k}: {len(samples)} samples -> {path}")
    return samples, path


def _finetuned_copy(cfg: LoopConfig, k: int, model, pairs: list, path: Path, log):
    """A copy of the built-in ``model`` fine-tuned on ``pairs`` with round k's settings (unchanged when there are
    none), saved to ``path``; returns (the copy, its fine-tuning record without the per-step losses)."""
    import dataclasses

    from morph_warp.generator.finetune import finetune

    tuned = model.copy()
    if pairs:
        record = finetune(tuned, pairs, dataclasses.replace(cfg.finetune, seed=cfg.seed + k), log=log)
        record = {key: v for key, v in record.items() if key != "losses"}
    else:
        record = {"stage": "finetune", "clips": 0, "skipped": "no accepted clips"}
    tuned.save(path)
    return tuned, record


def _refine_heldout(cfg: LoopConfig, generator, heldout: list[str], policy, rd: Path, stem: str, what: str, log):
    """The generator's samples of the held-out prompts, refined by ``policy`` and written to rd/STEM.npz/.json."""
    samples = _sample(generator, heldout, cfg.seed + _HELDOUT_SEED, "heldout_", cfg)
    part = _refine(cfg, policy, samples, log, what)
    _write_refined(part, rd / f"{stem}.npz", rd / f"{stem}.json")
    return part


def _control_arm(cfg: LoopConfig, k: int, rd: Path, input_model, samples: list, heldout: list[str], policy, log):
    """The control of round k (``--control``): a copy of the round's input generator fine-tuned with the same
    settings on its own samples as generated (no refinement, no selection), written to
    rd/generator_control.pt; its held-out samples refined by the round's policy (rd/heldout_control.*)."""
    control, _ = _finetuned_copy(cfg, k, input_model, list(samples), rd / "generator_control.pt", log)
    return _refine_heldout(cfg, control, heldout, policy, rd, "heldout_control",
                           f"round {k} held-out (control: fine-tuned on unrefined samples)", log)


def _run_round(cfg: LoopConfig, k: int, gens: _Generators, heldout: list[str], log) -> dict:
    """Round k (module docstring); returns its row (also written to round_k/round.json)."""
    from morph_warp.pipeline.policy import load_policy

    started = time.perf_counter()
    rd = Path(cfg.out) / f"round_{k}"
    rd.mkdir(parents=True, exist_ok=True)
    times = {}
    generator, generator_in = gens.current(rd / "generate"), gens.label()
    t = time.perf_counter()
    samples, samples_path = _round_samples(cfg, k, rd, generator, log)
    heldout_in = _sample(generator, heldout, cfg.seed + _HELDOUT_SEED, "heldout_", cfg)
    times["generate_s"] = time.perf_counter() - t
    refiner = train_refiner(cfg, k, rd, samples_path, log)
    times["refiner_s"] = refiner["seconds"]
    t = time.perf_counter()
    policy = load_policy(refiner["checkpoint"], device=cfg.device)
    both = _refine(cfg, policy, list(samples) + list(heldout_in), log, f"round {k} samples + held-out")
    train_part, before_part = _part(both, 0, len(samples)), _part(both, len(samples), len(both.clips))
    _write_refined(train_part, rd / "refined.npz", rd / "refine.json", humanml3d=rd / "humanml3d")
    _write_refined(before_part, rd / "heldout_before.npz", rd / "heldout_before.json")
    times["refine_s"] = time.perf_counter() - t
    t = time.perf_counter()
    if cfg.finetune_set == "selected":
        pairs = train_part.selected_motions()
    else:
        pairs = [c.refined_motion() for c in train_part.clips if c.accepted]
    input_model = gens.model
    finetune_record = gens.finetune(k, rd, pairs, log)
    times["finetune_s"] = time.perf_counter() - t
    control_part = None
    if cfg.control:
        t = time.perf_counter()
        control_part = _control_arm(cfg, k, rd, input_model, samples, heldout, policy, log)
        times["control_s"] = time.perf_counter() - t
    t = time.perf_counter()
    after_part = None
    if finetune_record is not None and finetune_record.get("clips"):
        after_part = _refine_heldout(cfg, gens.current(rd / "generate"), heldout, policy, rd, "heldout_after",
                                     f"round {k} held-out (fine-tuned)", log)
    times["evaluate_s"] = time.perf_counter() - t
    times["round_s"] = time.perf_counter() - started
    row = {"round": k, "generator_in": generator_in, "generator_out": str(gens.path) if gens.builtin else None,
           "generator_round": None if gens.builtin else gens.round, "refiner": refiner,
           "train_refine": train_part.summary(), "finetune": finetune_record, "finetune_set": cfg.finetune_set,
           "finetune_pairs": len(pairs), "heldout_before": evaluation(before_part),
           "heldout_after": evaluation(after_part) if after_part is not None else None,
           "heldout_control": evaluation(control_part) if control_part is not None else None, "timings": times}
    write_json(rd / ROUND_JSON, row)
    return json.loads((rd / ROUND_JSON).read_text())


def run_loop(cfg: LoopConfig, log=print) -> dict:
    """Run the rounds (module docstring).

    Returns:
        what ``OUT/loop.json`` holds: ``config``, ``initial_generator``, ``heldout_conditions``,
        ``rounds`` (one row per finished round).

    Raises:
        InputError: unusable settings or inputs (before anything is written for a setting; an
            external command's failure when it happens). KeyboardInterrupt when the refiner's
            training was interrupted (its checkpoint is written; ``--resume`` continues).
    """
    import warp as wp

    check(cfg)
    heldout = heldout_conditions(cfg)  # reads the prompt files: their errors come before anything is written
    round_conditions(cfg, 1)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    wp.config.enable_backward = False
    gens = _Generators(cfg, log)
    rows = finished_rounds(out, cfg.rounds) if cfg.resume else []
    for row in rows:
        log(f"round {row['round']}: finished earlier ({out / ('round_%d' % row['round']) / ROUND_JSON})")
        gens.resume_after(row)
    summary = {"config": _config_record(cfg), "initial_generator": gens.initial, "heldout_conditions": heldout,
               "rounds": rows}
    for k in range(len(rows) + 1, cfg.rounds + 1):
        rows.append(_run_round(cfg, k, gens, heldout, log))
        write_json(out / LOOP_JSON, summary)
        plot_rounds(rows, out / LOOP_PNG)
        log(f"round {k} done in {rows[-1]['timings']['round_s']:.0f} s: wrote {out / f'round_{k}' / ROUND_JSON}, "
            f"{out / LOOP_JSON}, {out / LOOP_PNG}")
    if rows and not (out / LOOP_JSON).exists():
        write_json(out / LOOP_JSON, summary)
        plot_rounds(rows, out / LOOP_PNG)
    return summary
