"""Config dataclasses to and from plain nested dicts (for checkpoints, JSON and resumed runs)."""

from __future__ import annotations

import dataclasses
import types
import typing


def unwrap_optional(tp):
    """(inner type, accepts None) of ``X | None`` / ``Optional[X]``; other types come back as (tp, False)."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(tp)) == 2:
            return args[0], True
    return tp, False


def config_to_dict(cfg) -> dict:
    """A dataclass as nested plain dicts (tuples as lists), fit for JSON and ``torch.load(weights_only=True)``."""

    def plain(v):
        if dataclasses.is_dataclass(v):
            return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, (tuple, list)):
            return [plain(x) for x in v]
        if isinstance(v, dict):
            return {str(k): plain(x) for k, x in v.items()}
        return v

    return plain(cfg)


def config_from_dict(cls, values: dict | None = None, overrides: dict | None = None):
    """Build dataclass ``cls`` from ``values`` (e.g. a saved config) updated by ``overrides``.

    Nested dataclass fields take nested dicts (merged key by key); lists become tuples where the
    field is a tuple; keys that ``cls`` does not have are ignored (a config saved by another
    version), missing keys take the field defaults. The dataclass's own checks (``__post_init__``)
    run as usual and may raise ``ValueError``.
    """
    values, overrides = dict(values or {}), dict(overrides or {})
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for f in dataclasses.fields(cls):
        tp, _ = unwrap_optional(hints[f.name])
        if dataclasses.is_dataclass(tp):
            if f.name in values or f.name in overrides:
                kwargs[f.name] = config_from_dict(tp, values.get(f.name), overrides.get(f.name))
            continue
        if f.name in overrides:
            v = overrides[f.name]
        elif f.name in values:
            v = values[f.name]
        else:
            continue
        if typing.get_origin(tp) is tuple and isinstance(v, list):
            v = tuple(v)
        kwargs[f.name] = v
    return cls(**kwargs)
