"""Config trees: nested frozen dataclasses, one override syntax, a dict form that round-trips.

Every command's settings are one tree of frozen dataclasses: ``jaxgen.dqn.DQNConfig`` and
``jaxgen.ga.GAConfig`` at the leaves, the study's ``jaxgen.experiments.ReproduceConfig`` (with
``env``, ``ga`` and ``dqn`` nodes) and the commands' own trees above them. This module gives
every tree the same three operations:

  * ``override(config, ["dqn.lr=3e-4", "ga.population_size=32"])``: a dotted path and a value
    in text, parsed by the field's annotation (``true`` / ``false``, numbers, ``a,b,c`` for a
    tuple, ``none`` for an optional field left empty). The changed nodes are rebuilt with
    ``dataclasses.replace``, so an override is validated by the dataclass's own
    ``__post_init__``, exactly as a constructor argument is; a path that names no setting
    raises ValueError listing the ones there are. The command line's ``--set PATH=VALUE ...``
    is this function.
  * ``to_dict(config)``: plain JSON types (what every results file records).
  * ``from_dict(cls, data)``: the tree back from that dict (``--config results.json``).

A field annotated as a mapping of another dataclass's fields (``ReproduceConfig.variant_dqn``:
``DQNConfig`` fields the ``+`` rows set) is named in the class's ``CONFIG_MAPPINGS``
(``{"variant_dqn": DQNConfig}``); ``variant_dqn.planner_bias=1`` sets one entry,
``variant_dqn=none`` empties it.

Written here rather than taken from tyro or ml_collections' config flags: those build the whole
command line from the dataclasses, while jaxgen's commands keep their argparse front ends (one
line on stderr and exit 2 for a bad value) and need only these three functions on top of the
dataclasses' own validation.
"""

from __future__ import annotations

import dataclasses
import json
import types
import typing
from collections.abc import Iterable, Mapping
from typing import Any, TypeVar

T = TypeVar("T")

NONE = "none"  # the text of an empty optional field (and of an empty mapping field)


def override(config: T, items: Iterable[str]) -> T:
    """``config`` with each ``PATH=VALUE`` item of ``items`` applied in turn (module docstring).

    Raises ValueError naming the item: no ``=``, a path that names no setting (with the
    settings there are), a value the field's type does not take, or what the dataclass's own
    validation says of the new value."""
    for item in items:
        path, sep, text = str(item).partition("=")
        if not sep or not path:
            raise ValueError(f"an override is PATH=VALUE (e.g. dqn.lr=3e-4), got {item!r}")
        try:
            config = _set(config, path.split("."), text)
        except ValueError as err:
            raise ValueError(f"{item}: {err}") from None
    return config


def settings(config: Any, prefix: str = "") -> list[str]:
    """Every path ``override`` takes on ``config`` (leaves only), in field order."""
    out: list[str] = []
    for field in dataclasses.fields(config):
        value = getattr(config, field.name)
        if dataclasses.is_dataclass(value):
            out.extend(settings(value, f"{prefix}{field.name}."))
        else:
            out.append(prefix + field.name)
    return out


def to_dict(config: Any) -> Any:
    """``config`` (a dataclass tree, or a value in one) as plain JSON types: dataclasses as
    dicts, tuples as lists, mapping fields as dicts."""
    if dataclasses.is_dataclass(config) and not isinstance(config, type):
        mappings = getattr(config, "CONFIG_MAPPINGS", {})
        out = {}
        for field in dataclasses.fields(config):
            value = getattr(config, field.name)
            out[field.name] = dict(value) if field.name in mappings else to_dict(value)
        return out
    if isinstance(config, (tuple, list)):
        return [to_dict(v) for v in config]
    if isinstance(config, Mapping):
        return {k: to_dict(v) for k, v in config.items()}
    return config


def from_dict(cls: type[T], data: Mapping[str, Any]) -> T:
    """The ``cls`` tree of ``to_dict``'s output (missing fields take their defaults; lists
    become tuples). Raises ValueError naming an unknown field, or what validation says."""
    if not isinstance(data, Mapping):
        raise ValueError(f"a {cls.__name__} is a mapping of its fields, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ValueError(
            f"{', '.join(map(repr, unknown))}: not a {cls.__name__} field"
            f" (fields: {', '.join(fields)})"
        )
    kwargs = {}
    for name, value in data.items():
        kind = _dataclass_type(hints[name])
        if kind is not None and isinstance(value, Mapping):
            kwargs[name] = from_dict(kind, value)
        elif name in getattr(cls, "CONFIG_MAPPINGS", {}):
            kwargs[name] = dict(value)
        else:
            kwargs[name] = _tuples(value)
    return cls(**kwargs)


# ------------------------------------------------------------------------------------ internals


def _set(node: Any, path: list[str], text: str) -> Any:
    """``node`` with the field at ``path`` set from ``text`` (rebuilt with replace)."""
    if not dataclasses.is_dataclass(node):
        raise ValueError(f"{'.'.join(path)!r} is not a setting")
    name, rest = path[0], path[1:]
    names = [f.name for f in dataclasses.fields(node) if f.init]
    if name not in names:
        where = type(node).__name__
        raise ValueError(f"{name!r} is not a setting of {where} (settings: {', '.join(names)})")
    current = getattr(node, name)
    mappings = getattr(node, "CONFIG_MAPPINGS", {})
    if name in mappings:
        return dataclasses.replace(
            node, **{name: _set_mapping(current, mappings[name], rest, text)}
        )
    if dataclasses.is_dataclass(current):
        if not rest:
            raise ValueError(f"{name!r} is a group of settings: set {name}.<setting>")
        return dataclasses.replace(node, **{name: _set(current, rest, text)})
    if rest:
        raise ValueError(f"{name!r} is a setting, not a group: {name}={text}")
    annotation = typing.get_type_hints(type(node))[name]
    return dataclasses.replace(node, **{name: parse(text, annotation, current)})


def _set_mapping(current: Any, kind: type, rest: list[str], text: str) -> dict[str, Any]:
    """A mapping field (``CONFIG_MAPPINGS``) with one entry set (or emptied by ``none``)."""
    entries = dict(current)
    if not rest:
        if text != NONE:
            raise ValueError(f"a mapping is set entry by entry (name.<field>=value) or to {NONE}")
        return {}
    if len(rest) != 1:
        raise ValueError(f"{'.'.join(rest)!r} is not a {kind.__name__} field")
    (key,) = rest
    hints = typing.get_type_hints(kind)
    if key not in hints:
        raise ValueError(f"{key!r} is not a {kind.__name__} field")
    default = next(f.default for f in dataclasses.fields(kind) if f.name == key)
    entries[key] = parse(text, hints[key], entries.get(key, default))
    return entries


def parse(text: str, annotation: Any, current: Any = None) -> Any:
    """The value of ``text`` for a field annotated ``annotation`` (``current``: its value now,
    read where the annotation says ``Any``). Raises ValueError saying what the field takes."""
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin in (typing.Union, types.UnionType):
        if type(None) in args and text == NONE:
            return None
        rest = [a for a in args if a is not type(None)]
        if len(rest) == 1:
            return parse(text, rest[0], current)
        annotation, origin, args = Any, None, ()
    if annotation is Any:
        try:
            return _tuples(json.loads(text))
        except json.JSONDecodeError:
            return text
    if annotation is bool:
        if text not in ("true", "false"):
            raise ValueError(f"takes true or false, got {text!r}")
        return text == "true"
    if annotation in (int, float):
        try:
            value = int(text) if annotation is int else float(text)
        except ValueError:
            raise ValueError(
                f"takes {'an integer' if annotation is int else 'a number'}, got {text!r}"
            ) from None
        return value
    if annotation is str:
        return text
    if origin is tuple:
        item = args[0] if args else str
        parts = [p for p in text.split(",")] if text else []
        return tuple(parse(p.strip(), item) for p in parts)
    raise ValueError(f"cannot be set from the command line (type {annotation})")


def _dataclass_type(annotation: Any) -> type | None:
    """The dataclass an annotation names (directly or as ``X | None``), else None."""
    for candidate in (annotation, *typing.get_args(annotation)):
        if isinstance(candidate, type) and dataclasses.is_dataclass(candidate):
            return candidate
    return None


def _tuples(value: Any) -> Any:
    """Lists (at any depth) as tuples: what the frozen, hashable configs hold."""
    if isinstance(value, list):
        return tuple(_tuples(v) for v in value)
    return value
