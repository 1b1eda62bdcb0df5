"""Dataclass configs from TOML-like dicts, with one-line errors that name the file and the key.

`from_dict(Cls, data, source)` fills a (possibly nested) dataclass from a dict: unknown keys,
missing required keys and wrong types are errors; a field annotated with a constraint
(`Colour`, `ColourSpan`, `Span`, `IntSpan`, or `Annotated[T, Within(lo, hi)]`) is checked where it is read, so
its error names the key and the expected range; what involves several fields is checked by the
dataclass' `__post_init__`, whose ValueError is re-raised with the location.
"""

from __future__ import annotations

import dataclasses
import tomllib
import types
import typing
from pathlib import Path
from typing import Annotated, Any, TypeVar

from .errors import WorkbenchError

T = TypeVar("T")


@dataclasses.dataclass(frozen=True)
class Within:
    """Every number of the value lies in [lo, hi]."""
    lo: float
    hi: float

    def problem(self, value) -> str | None:
        values = list(value) if isinstance(value, tuple) else [value]
        if all(self.lo <= v <= self.hi for v in values):
            return None
        what = "values" if isinstance(value, tuple) else "a value"
        return f"expected {what} in [{self.lo:g}, {self.hi:g}], got {_show(value)}"


@dataclasses.dataclass(frozen=True)
class Ordered:
    """A [low, high] range that is not empty."""

    def problem(self, value) -> str | None:
        return None if value[0] <= value[1] else f"expected [low, high] with low <= high, got {_show(value)} (empty)"


@dataclasses.dataclass(frozen=True)
class ChannelsOrdered:
    """A [low, high] pair of colours, every channel of low at most high's."""

    def problem(self, value) -> str | None:
        lo, hi = value
        if all(a <= b for a, b in zip(lo, hi)):
            return None
        return f"expected [low, high] colours with every channel of low <= high's, got [{_show(lo)}, {_show(hi)}]"


Colour = Annotated[tuple[float, float, float, float], Within(0.0, 1.0)]     # RGBA
Unit = Annotated[float, Within(0.0, 1.0)]                                     # a fraction, e.g. reflectivity
Span = Annotated[tuple[float, float], Ordered()]                              # uniform draw from [low, high]
IntSpan = Annotated[tuple[int, int], Ordered()]
ColourSpan = Annotated[tuple[Colour, Colour], ChannelsOrdered()]             # a shade between low and high


def _show(value) -> str:
    return f"[{', '.join(f'{v:g}' for v in value)}]" if isinstance(value, tuple) else f"{value:g}"


def _describe(value: Any) -> str:
    return f"{type(value).__name__} {value!r}"


def _convert(tp: Any, value: Any, source: str, key: str) -> Any:
    where = f"{source}: {key}"
    origin = typing.get_origin(tp)
    if origin is Annotated:
        value = _convert(tp.__origin__, value, source, key)
        for check in tp.__metadata__:
            problem = value is not None and check.problem(value)
            if problem:
                raise WorkbenchError(f"{where}: {problem}")
        return value
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise WorkbenchError(f"{where}: expected a table, got {_describe(value)}")
        return from_dict(tp, value, source, key)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return None if value is None else _convert(args[0], value, source, key)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise WorkbenchError(f"{where}: expected a list, got {_describe(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, source, f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise WorkbenchError(f"{where}: expected {len(args)} values, got {len(value)}")
        return tuple(_convert(a, v, source, f"{key}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise WorkbenchError(f"{where}: expected a number, got {_describe(value)}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise WorkbenchError(f"{where}: expected an integer, got {_describe(value)}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise WorkbenchError(f"{where}: expected a string, got {_describe(value)}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise WorkbenchError(f"{where}: expected true or false, got {_describe(value)}")
        return value
    return value


def read_value(tp: Any, value: Any, source: str, key: str) -> Any:
    """One value read as a field of type `tp` would be (its constraints checked)."""
    return _convert(tp, value, source, key)


def from_dict(cls: type[T], data: dict, source: str, prefix: str = "") -> T:
    """Build `cls` from `data`; errors read '<source>: <prefix.key>: what was expected'."""
    hints = typing.get_type_hints(cls, include_extras=True)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    where = f"{source}: {prefix}" if prefix else source
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise WorkbenchError(f"{where}: unknown key {unknown[0]!r}; expected one of: {', '.join(fields)}")
    kwargs = {}
    for name, f in fields.items():
        key = f"{prefix}.{name}" if prefix else name
        if name in data:
            kwargs[name] = _convert(hints[name], data[name], source, key)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise WorkbenchError(f"{where}: missing key {key!r}")
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as e:
        raise WorkbenchError(f"{where}: {e}") from None


def load_toml(path: Path) -> dict:
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise WorkbenchError(f"{path}: file not found") from None
    except UnicodeDecodeError as e:
        raise WorkbenchError(f"{path}: not UTF-8 text (byte {e.start})") from None
    except tomllib.TOMLDecodeError as e:
        raise WorkbenchError(f"{path}: not valid TOML: {e}") from None
