"""Helpers shared by the adapters: lazy message import, finiteness and range checks, quaternions."""

from __future__ import annotations

import importlib
import math
import numbers
from collections.abc import Sequence
from typing import Any

import numpy as np

from msg_adapters.errors import AdapterError, MessagePackageMissing

NONFINITE_POLICIES = ("raise", "keep", "zero")
OUT_OF_RANGE_POLICIES = ("raise", "clip")


def import_message(type_name: str) -> type:
    """The message class for ``"pkg/msg/Name"``, imported on first use."""
    try:
        pkg, kind, name = type_name.split("/")
    except ValueError:
        raise ValueError(f"ROS type name must look like 'pkg/msg/Name', got {type_name!r}") from None
    try:
        module = importlib.import_module(f"{pkg}.{kind}")
    except ImportError as e:
        raise MessagePackageMissing(
            f"{type_name} needs the Python package {pkg!r} (ROS message wheel 'ros-{pkg.replace('_', '-')}'"
            f" or a sourced ROS 2 install): {e}"
        ) from e
    return getattr(module, name)


def check_choice(option: str, value: Any, choices: Sequence[str]) -> str:
    if value not in choices:
        raise AdapterError(f"option {option}={value!r} is not one of {list(choices)}")
    return value


def get_attr_path(msg: Any, path: str, type_name: str) -> Any:
    """``msg.a.b.c`` for ``path="a.b.c"``, with an AdapterError naming the expected type."""
    obj = msg
    for part in path.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise AdapterError(
                f"expected a {type_name} message, got {type(msg).__name__} without field {path!r}"
            ) from None
    return obj


def apply_nonfinite(values: np.ndarray, policy: str, names: Sequence[str] | None, what: str) -> np.ndarray:
    """Apply the NaN/inf policy: 'raise' (AdapterError naming the elements), 'keep', or 'zero'."""
    bad = ~np.isfinite(values)
    if not bad.any() or policy == "keep":
        return values
    if policy == "zero":
        values = values.copy()
        values[bad] = 0.0
        return values
    idx = np.flatnonzero(bad)
    labels = [names[i] if names is not None and i < len(names) else f"[{i}]" for i in idx[:8]]
    more = f" (+{len(idx) - 8} more)" if len(idx) > 8 else ""
    raise AdapterError(
        f"{what}: non-finite value(s) at {', '.join(labels)}{more}: {values[idx[:8]].tolist()}"
    )


def as_bounds(value: float | Sequence[float] | None, size: int | None, option: str) -> np.ndarray | None:
    if value is None:
        return None
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim > 1:
        raise AdapterError(f"option {option} must be a number or a 1-D sequence, got shape {arr.shape}")
    if arr.ndim == 1 and size is not None and arr.size != size:
        raise AdapterError(f"option {option} has {arr.size} entries, the adapter produces {size} values")
    if np.isnan(arr).any():
        raise AdapterError(f"option {option} contains NaN")
    return arr


def apply_bounds(
    values: np.ndarray,
    low: np.ndarray | None,
    high: np.ndarray | None,
    policy: str,
    names: Sequence[str] | None,
    what: str,
) -> np.ndarray:
    """Check (policy 'raise') or clip (policy 'clip') values against optional low/high bounds."""
    if low is None and high is None:
        return values
    for b, opt in ((low, "low"), (high, "high")):
        if b is not None and b.ndim == 1 and b.size != values.size:
            raise AdapterError(
                f"{what}: option {opt} has {b.size} entries but the message gave {values.size}"
            )
    lo = -np.inf if low is None else low
    hi = np.inf if high is None else high
    if policy == "clip":
        return np.clip(values, lo, hi)
    with np.errstate(invalid="ignore"):
        bad = (values < lo) | (values > hi)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        label = names[i] if names is not None and i < len(names) else f"[{i}]"
        lo_i = float(np.broadcast_to(lo, values.shape)[i])
        hi_i = float(np.broadcast_to(hi, values.shape)[i])
        raise AdapterError(
            f"{what}: {label}={float(values[i])!r} outside [{lo_i}, {hi_i}] "
            f"({int(bad.sum())} value(s) out of range)"
        )
    return values


def quaternion_to_rpy(x: float, y: float, z: float, w: float, what: str) -> tuple[float, float, float]:
    """Roll, pitch, yaw (intrinsic Z-Y-X, as tf2's getRPY) of a quaternion; it is normalised first."""
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(n) or n < 1e-9:
        raise AdapterError(
            f"{what}: quaternion ({x}, {y}, {z}, {w}) has norm {n}; cannot compute roll/pitch/yaw"
        )
    x, y, z, w = x / n, y / n, z / n, w / n
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def to_int_actions(action: Any, n_groups: int, what: str) -> np.ndarray:
    """``action`` (an int, or ints of shape (n_groups,)) as an int64 array of shape (n_groups,).

    Integer types only: floats (even 2.0) and booleans are rejected, so a wrong policy output is
    not silently truncated.
    """
    if isinstance(action, (bool, np.bool_)):
        raise AdapterError(f"{what}: action must be an integer, got a boolean {action!r}")
    if isinstance(action, numbers.Integral):
        arr = np.asarray([int(action)], dtype=np.int64)
    else:
        arr = np.asarray(action)
        if arr.dtype == np.bool_ or not np.issubdtype(arr.dtype, np.integer):
            if arr.dtype == object and all(
                isinstance(a, numbers.Integral) and not isinstance(a, (bool, np.bool_)) for a in arr.ravel()
            ):
                arr = arr.astype(np.int64)
            else:
                raise AdapterError(f"{what}: action must be integer(s), got dtype {arr.dtype}: {action!r}")
        arr = arr.astype(np.int64).reshape(-1)
    if arr.size != n_groups:
        raise AdapterError(f"{what}: expected {n_groups} action(s), got {arr.size}: {arr.tolist()}")
    return arr


def check_action_range(actions: np.ndarray, n_actions: Sequence[int], what: str) -> None:
    for g, (a, n) in enumerate(zip(actions.tolist(), n_actions, strict=True)):
        if not 0 <= a < n:
            group = f" (group {g})" if len(n_actions) > 1 else ""
            raise AdapterError(f"{what}: action {a}{group} outside [0, {n - 1}]")


def check_n_actions(value: Any, option: str = "n_actions") -> tuple[int, ...]:
    """Normalise n_actions (an int, or one int per group) to a tuple of positive ints."""
    if isinstance(value, numbers.Integral):
        vals = [value]
    elif isinstance(value, (list, tuple, np.ndarray)):
        vals = list(np.asarray(value, dtype=object).reshape(-1))
    else:
        vals = []
    if not vals:
        raise AdapterError(f"option {option} is required: the number of discrete actions (per group)")
    out = []
    for v in vals:
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Integral) or int(v) < 1:
            raise AdapterError(f"option {option} must hold positive integers, got {value!r}")
        out.append(int(v))
    return tuple(out)
