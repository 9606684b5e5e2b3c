"""Command-line flags generated from config dataclasses, with the field docstrings as ``--help``.

A field ``name`` of a dataclass becomes the flag ``--name`` (underscores as dashes); a field whose
type is itself a dataclass becomes a group of flags prefixed with its name and a dot, so
``TrainConfig.env.k_pos`` is ``--env.k-pos`` and ``TrainConfig.ppo.learning_rate`` is
``--ppo.learning-rate``. The help text of a flag is the string literal written under the field in
the class body (the cleanrl convention), followed by its default.

Value syntax by field type: ``int``/``float``/``str`` one value; ``bool`` a pair ``--x`` /
``--no-x``; ``X | None`` one value or ``none``; ``tuple[int, ...]`` one or more values (``none`` for empty where the
default is empty); ``dict``
a JSON object; ``field(metadata={"metavar": "PATH"})`` names a flag's value in the usage line.
Flags default to "not given" (``argparse.SUPPRESS``), so :func:`overrides_from_args` returns only
what the user typed (a resumed run starts from its saved configs and applies those), and
``morph_warp.pipeline.config_dicts.config_from_dict`` builds the config from them.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import json
import textwrap
import typing
from functools import lru_cache

from morph_warp.pipeline.config_dicts import unwrap_optional

_DEST_SEP = "__"  # argparse dest of "env.k_pos" is "env__k_pos" (a valid attribute name)


@lru_cache(maxsize=None)
def field_docs(cls) -> dict[str, str]:
    """{field name: docstring} of a dataclass, from the string literal under each annotated field.

    Fields without such a literal are absent. Inherited fields are looked up in the base classes.
    """
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            source = textwrap.dedent(inspect.getsource(klass))
        except (OSError, TypeError):
            continue
        body = ast.parse(source).body[0].body
        for stmt, nxt in zip(body, body[1:]):
            if (isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name)
                    and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant)
                    and isinstance(nxt.value.value, str)):
                docs[stmt.target.id] = " ".join(nxt.value.value.split())
    return docs


def _scalar_parser(tp, optional: bool, flag: str):
    def parse(text: str):
        if optional and text.lower() == "none":
            return None
        if tp is bool:
            if text.lower() in ("1", "true", "yes", "on"):
                return True
            if text.lower() in ("0", "false", "no", "off"):
                return False
            raise argparse.ArgumentTypeError(f"{flag}: expected true or false, got {text!r}")
        return tp(text)

    parse.__name__ = getattr(tp, "__name__", "value")  # argparse names the type in its error message
    return parse


class _ValuesOrNone(argparse.Action):
    """Stores a tuple flag's values, or an empty list for a lone ``none``."""

    def __call__(self, parser, namespace, values, option_string=None):
        if any(v is None for v in values):
            if len(values) > 1:
                parser.error(f"{option_string}: 'none' stands alone")
            values = []
        setattr(namespace, self.dest, values)


def _parse_json_object(text: str) -> dict:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as err:
        raise argparse.ArgumentTypeError(f"not JSON: {err.msg}") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError("expected a JSON object")
    return value


def _default_text(f: dataclasses.Field) -> str:
    if f.default is not dataclasses.MISSING:
        value = f.default
    elif f.default_factory is not dataclasses.MISSING:
        value = f.default_factory()
    else:
        return "required"
    if isinstance(value, (tuple, list)):
        return "default: " + (" ".join(map(str, value)) if len(value) else "empty")
    if isinstance(value, dict):
        return "default: " + json.dumps(value)
    return f"default: {value}"


def flag_name(path: str) -> str:
    """``env.k_pos`` -> ``--env.k-pos``."""
    return "--" + path.replace("_", "-")


def add_dataclass_arguments(parser, cls, prefix: str = "", aliases: dict | None = None, exclude=(),
                            default_texts: dict | None = None) -> list[str]:
    """Add one flag per field of dataclass ``cls`` (recursing into dataclass-typed fields).

    Args:
        parser: an ``argparse.ArgumentParser`` (or argument group).
        cls: the dataclass.
        prefix: dotted path of ``cls`` inside the root config ("" for the root).
        aliases: {dotted field path: extra option strings}, e.g. ``{"env.world_count": ["--worlds"]}``.
        exclude: dotted field paths that get no flag (set by the caller some other way).
        default_texts: {dotted field path: what the help says of its default}, for fields whose default the
            caller resolves itself (e.g. ``{"env.world_count": "4096 with --device cuda, else 64"}``).

    Returns:
        The dotted field paths that received flags.
    """
    aliases = aliases or {}
    default_texts = default_texts or {}
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    added: list[str] = []
    group = parser
    if prefix:
        title = prefix.rstrip(".")
        group = parser.add_argument_group(f"{title} ({cls.__name__})", (inspect.getdoc(cls) or "").split("\n")[0])
    for f in dataclasses.fields(cls):
        path = prefix + f.name
        if path in exclude:
            continue
        tp, optional = unwrap_optional(hints[f.name])
        if dataclasses.is_dataclass(tp):
            added += add_dataclass_arguments(parser, tp, path + ".", aliases, exclude, default_texts)
            continue
        flag = flag_name(path)
        help_text = docs.get(f.name, "")
        default = f"default: {default_texts[path]}" if path in default_texts else _default_text(f)
        if "default:" not in help_text:  # a docstring that names its default itself (e.g. "default: no limit") keeps it
            help_text = f"{help_text} ({default})" if help_text else f"({default})"
        help_text = help_text.replace("%", "%%")
        kwargs = dict(dest=path.replace(".", _DEST_SEP), default=argparse.SUPPRESS, help=help_text)
        required = f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        if required:
            kwargs["required"] = True
        origin = typing.get_origin(tp)
        if tp is bool and not optional:
            kwargs["action"] = argparse.BooleanOptionalAction
        elif origin in (tuple, list):
            args = typing.get_args(tp)
            inner = args[0] if args else str
            # a field that defaults to empty takes 'none' for empty, so a flag can undo a saved value (--init)
            can_be_empty = f.default_factory is dataclasses.MISSING and f.default == ()
            kwargs.update(nargs="+", type=_scalar_parser(inner, can_be_empty, flag), metavar=inner.__name__.upper())
            if can_be_empty:
                kwargs["action"] = _ValuesOrNone
                kwargs["help"] = kwargs["help"] + "; 'none' for empty"
        elif tp is dict or origin is dict:
            kwargs.update(type=_parse_json_object, metavar="JSON")
        elif tp in (int, float, str, bool):
            kwargs.update(type=_scalar_parser(tp, optional, flag), metavar=tp.__name__.upper())
        else:
            raise TypeError(f"{cls.__name__}.{f.name}: no flag syntax for type {tp!r}")
        if "metavar" in f.metadata:
            kwargs["metavar"] = f.metadata["metavar"]
        group.add_argument(flag, *aliases.get(path, ()), **kwargs)
        added.append(path)
    return added


def overrides_from_args(args: argparse.Namespace, paths) -> dict:
    """The values the user gave, as a nested dict ``{"env": {"k_pos": 50.0}, "seed": 3}``."""
    out: dict = {}
    for path in paths:
        dest = path.replace(".", _DEST_SEP)
        if not hasattr(args, dest):
            continue
        node = out
        *parents, leaf = path.split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = getattr(args, dest)
    return out


class _DeferredParser(argparse.ArgumentParser):
    """An argument parser whose arguments are added by a callback on first use (parsing or help)."""

    _populate = None

    def _ensure_populated(self) -> None:
        populate, self._populate = self._populate, None
        if populate is not None:
            populate(self)

    def parse_known_args(self, args=None, namespace=None):
        self._ensure_populated()
        return super().parse_known_args(args, namespace)

    def format_usage(self):
        self._ensure_populated()
        return super().format_usage()

    def format_help(self):
        self._ensure_populated()
        return super().format_help()


def defer_arguments(parser: argparse.ArgumentParser, populate) -> None:
    """Call ``populate(parser)`` only when ``parser`` first parses or prints help.

    A subcommand whose flags come from config classes in modules that import torch, Warp or Newton
    uses this so that building the ``morph-warp`` parser (``morph-warp --help``, other commands)
    does not import them.
    """
    parser.__class__ = type("Deferred" + type(parser).__name__, (_DeferredParser, type(parser)), {})
    parser._populate = populate
