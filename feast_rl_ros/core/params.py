"""Declarative hyperparameters: one source for defaults, types, ranges and descriptions.

Every learner setting is a dataclass field created with :func:`param`.  The preset loader
(:mod:`feast_rl_ros.config`) validates YAML files against these fields, and the ROS nodes declare
one ROS parameter per field with the same description and range, so a range or a description is
written exactly once.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class ParamInfo:
    """What a hyperparameter accepts.

    ``low``/``high`` bound numbers (and every element of a list); ``choices`` restricts strings;
    ``live`` says whether a running node may change it (``False``: structural, e.g. layer sizes).
    """

    doc: str
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] | None = None
    live: bool = True


def param(default: Any, doc: str, low: float | None = None, high: float | None = None,
          choices: tuple[str, ...] | None = None, live: bool = True) -> Any:
    """A dataclass field carrying a :class:`ParamInfo` in its metadata."""
    info = ParamInfo(doc=doc, low=low, high=high, choices=choices, live=live)
    if isinstance(default, list):
        return dataclasses.field(default_factory=lambda d=tuple(default): list(d),
                                 metadata={"param": info})
    return dataclasses.field(default=default, metadata={"param": info})


def param_fields(cls: type) -> dict[str, tuple[dataclasses.Field, ParamInfo]]:
    """The :func:`param` fields of a dataclass type, by name, in declaration order."""
    return {f.name: (f, f.metadata["param"]) for f in dataclasses.fields(cls) if "param" in f.metadata}


def field_default(f: dataclasses.Field) -> Any:
    if f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
        return f.default_factory()  # type: ignore[misc]
    return f.default


class ParamError(ValueError):
    """A hyperparameter value that is unknown, of the wrong type, or out of range."""


RENAMED: dict[str, str] = {"learn": "plasticity"}
"""Old parameter names and their new ones: a file or override with an old name is refused
(never silently ignored) with :func:`renamed_hint` naming the new one."""


def upgrade_names(values: dict[str, Any]) -> dict[str, Any]:
    """``values`` with old names given their new ones: for what this package wrote itself (a
    checkpoint's settings), never for a user's file, whose old names are refused."""
    return {RENAMED.get(k, k): v for k, v in values.items()}


def renamed_hint(names: list[str] | set[str]) -> str:
    """`` ('learn' is now 'plasticity')`` for the old names among ``names``; '' when none is."""
    old = [f"'{n}' is now '{RENAMED[n]}'" for n in sorted(names) if n in RENAMED]
    return f" ({'; '.join(old)})" if old else ""


def clip(text: str, limit: int = 80) -> str:
    """``text`` cut to about ``limit`` characters, saying how long it was (a message never
    prints a whole blob)."""
    return text if len(text) <= limit else text[:limit - 15] + f"... ({len(text)} chars)"


def _short(value: Any, limit: int = 80) -> str:
    return clip(repr(value), limit)


def _type_of(default: Any) -> str:
    if isinstance(default, bool):
        return "bool"
    if isinstance(default, int):
        return "int"
    if isinstance(default, float):
        return "float"
    if isinstance(default, str):
        return "str"
    if isinstance(default, list):
        return "list"
    raise TypeError(f"unsupported parameter default {default!r}")


def check_value(name: str, value: Any, f: dataclasses.Field, info: ParamInfo) -> Any:
    """Return ``value`` coerced to the field's type, or raise :class:`ParamError` with a reason."""
    default = field_default(f)
    kind = _type_of(default)
    if kind == "bool":
        if not isinstance(value, bool):
            raise ParamError(f"'{name}' must be true or false, got {_short(value)}")
        return value
    if kind == "str":
        if not isinstance(value, str):
            raise ParamError(f"'{name}' must be a string, got {_short(value)}")
        if info.choices is not None and value not in info.choices:
            raise ParamError(f"'{name}' must be one of {list(info.choices)}, got {_short(value)}")
        return value
    if kind == "list":
        if not isinstance(value, (list, tuple)):
            raise ParamError(f"'{name}' must be a list, got {_short(value)}")
        items = list(value)
        out = []
        for item in items:
            if isinstance(item, bool) or not isinstance(item, (int, float)):
                raise ParamError(f"'{name}' must be a list of numbers, got {_short(value)}")
            out.append(_check_number(name, item, info))
        if default and all(isinstance(d, int) for d in default):
            if any(float(v) != int(v) for v in out):
                raise ParamError(f"'{name}' must be a list of integers, got {_short(value)}")
            return [int(v) for v in out]
        return [float(v) for v in out]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParamError(f"'{name}' must be a number, got {_short(value)}")
    if kind == "int":
        if float(value) != int(value):
            raise ParamError(f"'{name}' must be an integer, got {_short(value)}")
        value = int(value)
    else:
        value = float(value)
    return _check_number(name, value, info)


def _check_number(name: str, value: float, info: ParamInfo) -> float:
    if isinstance(value, float) and not math.isfinite(value):
        raise ParamError(f"'{name}' must be finite, got {_short(value)}")
    if info.low is not None and value < info.low:
        raise ParamError(f"'{name}' must be >= {info.low}, got {_short(value)}")
    if info.high is not None and value > info.high:
        raise ParamError(f"'{name}' must be <= {info.high}, got {_short(value)}")
    return value


def build(cls: type, values: dict[str, Any], where: str = "") -> Any:
    """Validate ``values`` against ``cls``'s params and construct it (unknown keys are errors)."""
    fields = param_fields(cls)
    prefix = f"{where}: " if where else ""
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ParamError(f"{prefix}unknown key(s) {unknown}{renamed_hint(unknown)}; known keys:"
                         f" {sorted(fields)}")
    kwargs = {}
    for name, value in values.items():
        f, info = fields[name]
        try:
            kwargs[name] = check_value(name, value, f, info)
        except ParamError as exc:
            raise ParamError(f"{prefix}{exc}") from None
    obj = cls(**kwargs)
    validate = getattr(obj, "validate", None)
    if validate is not None:
        try:
            validate()
        except ParamError as exc:
            raise ParamError(f"{prefix}{exc}") from None
    return obj
