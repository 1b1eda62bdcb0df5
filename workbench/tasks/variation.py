"""A task file's `[vary]` table: values of the task's config drawn anew for every episode.

    [vary]
    "object.size.0" = [0.032, 0.046]                            # a number: uniform in [low, high]
    "object.color" = [[0.5, 0.4, 0.3, 1], [0.95, 0.95, 0.92, 1]]  # a colour: a shade between the two

A key is a dotted path to a number of the task's config (a list's element by its index) or to
one of its colours. Both ends of every range are read at load as the file's own value would be
(type, range, the table's own checks), so no episode can draw a config the file could not hold.
Any task kind takes any key: the mechanism knows nothing of the tasks.
"""

from __future__ import annotations

import dataclasses
import typing

import numpy as np

from ..utils.config import Colour, ColourSpan, IntSpan, Span, read_value
from ..utils.errors import WorkbenchError


def _field_type(obj, name: str, where: str):
    if not dataclasses.is_dataclass(obj) or name not in {f.name for f in dataclasses.fields(obj)}:
        names = ", ".join(f.name for f in dataclasses.fields(obj)) if dataclasses.is_dataclass(obj) else "(none)"
        raise WorkbenchError(f"{where}: no setting {name!r} to vary; expected one of: {names}")
    return typing.get_type_hints(type(obj), include_extras=True)[name]


def _base(tp):
    return tp.__origin__ if typing.get_origin(tp) is typing.Annotated else tp


def replace_path(obj, parts: list[str], value):
    """`obj` with the value at the dotted path replaced (dataclasses rebuilt, so their checks run)."""
    name, rest = parts[0], parts[1:]
    current = getattr(obj, name)
    if not rest:
        new = value
    elif isinstance(current, tuple) and len(rest) == 1:
        items = list(current)
        items[int(rest[0])] = value
        new = tuple(items)
    else:
        new = replace_path(current, rest, value)
    return dataclasses.replace(obj, **{name: new})


@dataclasses.dataclass(frozen=True)
class Varied:
    key: str
    parts: list[str]
    kind: str                    # "float", "int" or "colour"
    span: tuple


class Variation:
    def __init__(self, table: dict, config, source: str):
        self.entries: list[Varied] = []
        for key, raw in table.items():
            where = f"{source}: vary.{key}"
            parts = key.split(".")
            field_parts = parts[:-1] if parts[-1].isdigit() else parts     # the setting; then its element
            owner = config
            for part in field_parts[:-1]:
                _field_type(owner, part, where)
                owner = getattr(owner, part)
            kind, field_tp = self._kind(owner, parts, where)
            span_tp = {"float": Span, "int": IntSpan, "colour": ColourSpan}[kind]
            span = read_value(span_tp, raw, source, f"vary.{key}")
            for end in span:          # both ends, checked as the file's own value would be
                try:
                    leaf = replace_path(config, parts, end)
                except (ValueError, TypeError) as e:
                    raise WorkbenchError(f"{where}: at {end}: {e}") from None
                for part in field_parts:
                    leaf = getattr(leaf, part)
                read_value(field_tp, leaf, source, f"vary.{key}")
            self.entries.append(Varied(key, parts, kind, span))

    @staticmethod
    def _kind(owner, parts: list[str], where: str):
        if parts[-1].isdigit():
            name, index = parts[-2], int(parts[-1])
            tp = _field_type(owner, name, where)
            args = typing.get_args(_base(tp))
            value = getattr(owner, name)
            if typing.get_origin(_base(tp)) is not tuple or index >= len(value):
                raise WorkbenchError(f"{where}: {name} has no element {index}")
            elem = args[0] if len(args) == 2 and args[1] is Ellipsis else args[index]
        else:
            tp = _field_type(owner, parts[-1], where)
            elem = tp
        if tp == Colour and not parts[-1].isdigit():
            return "colour", tp
        base = _base(elem)
        if base is float or base == (float | None):
            return "float", tp
        if base is int:
            return "int", tp
        raise WorkbenchError(f"{where}: only numbers and colours can vary; this setting is {base}")

    def draw(self, config, rng: np.random.Generator):
        """This episode's config and the values drawn, by key."""
        drawn = {}
        for e in self.entries:
            lo, hi = e.span
            if e.kind == "int":
                value = int(rng.integers(lo, hi + 1))
            elif e.kind == "colour":                  # one shade between the two colours
                u = rng.uniform()
                value = tuple(float(a + u * (b - a)) for a, b in zip(lo, hi))
            else:
                value = float(rng.uniform(lo, hi))
            config = replace_path(config, e.parts, value)
            drawn[e.key] = [round(v, 5) for v in value] if isinstance(value, tuple) else round(value, 6)
        return config, drawn
