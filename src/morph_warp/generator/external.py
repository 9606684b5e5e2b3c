"""Adapters for external generators (MDM, MoMask, T2M-GPT, EDGE, ...): a command template, or a
directory of outputs the generator already wrote.

Command template (``CommandGenerator``): a command line with placeholders, e.g.
``python sample.py --prompts {prompts} --out {out}``. For each request morph-warp writes the prompts
to a text file (one per line), creates an empty output directory and runs the command with:

=============  ===============================================================================
placeholder    value
=============  ===============================================================================
``{prompts}``  path of the prompt file (UTF-8, one prompt per line)          (required)
``{out}``      path of the directory the command must write motion files into  (required)
``{count}``    number of prompts
``{seed}``     the sampling seed morph-warp asks for
``{round}``    the loop round whose weights to sample with (0: the original generator)
=============  ===============================================================================

The template is split into arguments first (``shlex.split``, POSIX rules) and each argument is
then filled in, so the command runs without a shell and a value is never parsed again: spaces,
quotes or ``;`` in a path or prompt cannot change the command. The command must exit with status
0 and leave motion files (any format morph-warp reads: HumanML3D joints ``.npy``, MDM
``results.npy``, our ``.npz``, AMASS, BVH) in ``{out}``, in sorted file-name order one clip per
prompt (zero-padded names such as ``0000.npy``) or one file holding all of them in prompt order
(MDM's ``results.npy``). Clip i is paired with prompt i; the prompt becomes its ``condition`` (a
text stored in the file is kept as ``source["file_condition"]``).

Directory of outputs (``DirectoryGenerator``): every motion file under a directory, sorted by
path; a clip's condition is the text stored with it (MDM ``text``, our ``condition``) or, for a
HumanML3D joints file ``X/NAME.npy``, the first caption of ``X/../texts/NAME.txt``.

Fine-tuning an external generator is its own training script's job: ``morph-warp refine
--humanml3d DIR`` writes the selected motions in HumanML3D's layout, and :func:`run_finetune_command`
runs a template with ``{data}`` (that directory) and ``{round}`` after each loop round.
"""

from __future__ import annotations

import shlex
import string
import subprocess
import tempfile
from pathlib import Path

from morph_warp.errors import InputError

SAMPLE_FIELDS = frozenset({"prompts", "out", "count", "seed", "round"})
SAMPLE_REQUIRED = frozenset({"prompts", "out"})
FINETUNE_FIELDS = frozenset({"data", "round", "prompts"})
FINETUNE_REQUIRED = frozenset({"data"})
MOTION_SUFFIXES = (".npy", ".npz", ".bvh")


def template_fields(template: str, flag: str, allowed, required) -> list[str]:
    """The template's arguments (``shlex.split``) after checking its placeholders.

    Raises:
        InputError (on ``flag``): unbalanced quotes, an unknown or positional placeholder, a
            required one missing, bad brace syntax, or an empty command.
    """
    try:
        args = shlex.split(template)
    except ValueError as err:
        raise InputError(flag, f"cannot split the command: {err}") from None
    if not args:
        raise InputError(flag, "the command is empty")
    seen = set()
    for arg in args:
        try:
            parsed = list(string.Formatter().parse(arg))
        except ValueError as err:
            raise InputError(flag, f"bad placeholder syntax in {arg!r}: {err} (write {{{{ and }}}} for literal braces)") from None
        for _, name, spec, conversion in parsed:
            if name is None:
                continue
            if name not in allowed or spec or conversion:
                known = ", ".join("{" + f + "}" for f in sorted(allowed))
                raise InputError(flag, f"unknown placeholder {{{name}}} (known: {known})")
            seen.add(name)
    missing = set(required) - seen
    if missing:
        raise InputError(flag, "the command needs " + " and ".join("{" + f + "}" for f in sorted(missing)))
    return args


def build_command(template: str, values: dict, flag: str = "--generator-cmd", allowed=SAMPLE_FIELDS,
                  required=SAMPLE_REQUIRED) -> list[str]:
    """The argument list of a template with ``values`` filled in, each argument formatted on its own
    (module docstring: nothing is parsed by a shell, a value never splits into several arguments)."""
    args = template_fields(template, flag, allowed, required)
    text_values = {k: str(v) for k, v in values.items()}
    return [arg.format(**text_values) for arg in args]


def run_command(argv: list[str], flag: str, cwd=None, timeout: float | None = None) -> subprocess.CompletedProcess:
    """Run an argument list (no shell); InputError on ``flag`` if it cannot start, times out or fails,
    with the last line it printed on stderr."""
    try:
        done = subprocess.run(argv, cwd=cwd, capture_output=True, text=True, timeout=timeout, check=False)
    except FileNotFoundError:
        raise InputError(flag, f"cannot run {argv[0]!r}: no such program") from None
    except PermissionError:
        raise InputError(flag, f"cannot run {argv[0]!r}: permission denied") from None
    except subprocess.TimeoutExpired:
        raise InputError(flag, f"the command did not finish within {timeout:g} s") from None
    if done.returncode != 0:
        tail = [line for line in (done.stderr or "").splitlines() if line.strip()]
        last = f": {tail[-1].strip()}" if tail else ""
        raise InputError(flag, f"the command exited with status {done.returncode}{last}")
    return done


def motion_files(directory) -> list[Path]:
    """Motion files (.npy, .npz, .bvh) under ``directory``, sorted by path (hidden files skipped)."""
    d = Path(directory)
    return sorted(p for p in d.rglob("*") if p.is_file() and p.suffix.lower() in MOTION_SUFFIXES
                  and not any(part.startswith(".") for part in p.relative_to(d).parts))


def _humanml3d_text(path: Path) -> str:
    """The first caption of ``path.parent/../texts/<stem>.txt`` (HumanML3D layout), or ""."""
    text_file = path.parent.parent / "texts" / f"{path.stem}.txt"
    if not text_file.is_file():
        return ""
    try:
        for line in text_file.read_text(encoding="utf-8").splitlines():
            caption = line.split("#", 1)[0].strip()
            if caption:
                return caption
    except (OSError, UnicodeDecodeError):
        return ""
    return ""


def read_directory(directory, fps: float | None = None, format: str | None = None) -> list:
    """Every clip of the motion files under ``directory`` (sorted by path), with HumanML3D texts attached.

    Raises:
        InputError: no motion files, or an unreadable one.
    """
    from morph_warp.motion.formats import read_motions

    files = motion_files(directory)
    if not files:
        raise InputError(directory, "holds no motion files (.npy, .npz, .bvh)")
    clips = []
    for f in files:
        for m in read_motions(f, format=format, fps=fps):
            if not m.condition and m.source.get("format") == "humanml3d":
                m = m.copy(condition=_humanml3d_text(f))
            clips.append(m)
    return clips


def pair_with_prompts(clips, prompts, where) -> list:
    """Clip i gets prompt i as its condition (its own text kept as ``source["file_condition"]``).

    Raises:
        InputError: the clip count differs from the prompt count.
    """
    if len(clips) != len(prompts):
        raise InputError(where, f"holds {len(clips)} clips for {len(prompts)} prompts; write one clip per prompt")
    out = []
    for m, prompt in zip(clips, prompts):
        source = dict(m.source)
        if m.condition and m.condition != prompt:
            source["file_condition"] = m.condition
        out.append(m.copy(condition=str(prompt), source=source))
    return out


class CommandGenerator:
    """An external generator run through a command template (module docstring).

    Args:
        template: the command line with placeholders.
        fps: frame rate of its output files, overriding theirs (HumanML3D/MDM files carry none: 20).
        format: input format of its output files, overriding auto-detection.
        timeout: seconds the command may run (None: no limit).
        workdir: where prompt files and output directories go (default: a temporary directory per call).
        round: the value of ``{round}``.
    """

    name = "command"
    fine_tunable = False

    def __init__(self, template: str, fps: float | None = None, format: str | None = None,
                 timeout: float | None = None, workdir=None, round: int = 0):
        template_fields(template, "--generator-cmd", SAMPLE_FIELDS, SAMPLE_REQUIRED)
        self.template = template
        self.fps, self.format, self.timeout = fps, format, timeout
        self.workdir = None if workdir is None else Path(workdir)
        self.round = int(round)

    def sample(self, conditions, seed: int = 0, name_prefix: str = "gen_", progress=None) -> list:
        """Run the command for ``conditions``; one Motion per prompt, named ``<name_prefix><i:06d>``."""
        prompts = [" ".join(str(c).split()) for c in conditions]
        if not prompts:
            raise InputError("--generator-cmd", "no prompts to generate for")
        if self.workdir is not None:
            return self._sample_in(self.workdir, prompts, seed, name_prefix, progress)
        with tempfile.TemporaryDirectory(prefix="morph-warp-gen-") as tmp:
            return self._sample_in(Path(tmp), prompts, seed, name_prefix, progress)

    def _sample_in(self, work: Path, prompts, seed, name_prefix, progress) -> list:
        import shutil

        from morph_warp.generator.conditions import write_prompts

        work.mkdir(parents=True, exist_ok=True)
        prompt_file = write_prompts(work / "prompts.txt", prompts)
        out = work / "out"
        if out.exists():
            shutil.rmtree(out)  # outputs of an earlier, interrupted call
        out.mkdir()
        argv = build_command(self.template, {"prompts": prompt_file.resolve(), "out": out.resolve(),
                                             "count": len(prompts), "seed": int(seed), "round": self.round})
        run_command(argv, "--generator-cmd", timeout=self.timeout)
        if not motion_files(out):
            raise InputError("--generator-cmd", f"the command wrote no motion files into {out}")
        clips = pair_with_prompts(read_directory(out, self.fps, self.format), prompts, "--generator-cmd")
        named = [m.copy(name=f"{name_prefix}{i:06d}", source={**m.source, "generator": "command",
                                                               "file_name": m.name}) for i, m in enumerate(clips)]
        if progress is not None:
            progress(len(named))
        return named


class DirectoryGenerator:
    """Existing outputs of an external generator: every motion file under ``directory`` (module docstring).

    ``sample()`` returns those clips; with ``conditions`` given they must be as many, and are paired in order.
    """

    name = "directory"
    fine_tunable = False

    def __init__(self, directory, fps: float | None = None, format: str | None = None):
        self.directory = Path(directory)
        if not self.directory.is_dir():
            raise InputError(self.directory, "no such directory" if not self.directory.exists() else "not a directory")
        self.fps, self.format = fps, format

    def sample(self, conditions=None, seed: int = 0, name_prefix: str | None = None, progress=None) -> list:
        clips = read_directory(self.directory, self.fps, self.format)
        if conditions is not None:
            clips = pair_with_prompts(clips, list(conditions), self.directory)
        if name_prefix is not None:
            clips = [m.copy(name=f"{name_prefix}{i:06d}") for i, m in enumerate(clips)]
        if progress is not None:
            progress(len(clips))
        return clips


def run_finetune_command(template: str, data, round: int, prompts=None, timeout: float | None = None) -> list[str]:
    """Run an external generator's fine-tuning command (``{data}``: a HumanML3D-layout directory of the
    selected motions, ``{round}``: the loop round, ``{prompts}``: optional prompt file); returns its argv."""
    values = {"data": Path(data).resolve(), "round": int(round), "prompts": "" if prompts is None else Path(prompts).resolve()}
    argv = build_command(template, values, "--finetune-cmd", FINETUNE_FIELDS, FINETUNE_REQUIRED)
    run_command(argv, "--finetune-cmd", timeout=timeout)
    return argv
