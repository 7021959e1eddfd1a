"""Action adapters: discrete action index(es) <-> a ROS message.

An action adapter is configured with the number of discrete actions of each action group and
turns the learner's integer action(s) into a message (:meth:`ActionAdapter.encode`, also the
call operator); :meth:`ActionAdapter.decode` goes back, validating every index::

    act = Int32MultiArrayAction(n_actions=[3, 2])      # two groups: 3 and 2 actions
    msg = act(np.array([2, 0]))                        # std_msgs/msg/Int32MultiArray, data=[2, 0]
    act.decode(msg)                                    # -> array([2, 0])
    act(np.array([3, 0]))                              # AdapterError: action 3 (group 0) outside [0, 2]

    drive = TwistTableAction(table=[[0.2, 0.0], [0.0, 0.5], [0.0, -0.5]])   # linear.x, angular.z
    drive(1)                                           # Twist(linear.x=0.0, angular.z=0.5)

Actions must be integers (Python ints, numpy integer scalars or integer arrays): floats and
booleans are rejected rather than truncated.  ``decode`` always returns an int64 array of shape
``(n_groups,)``.  Building a message imports its package on first use; nothing imports rclpy.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np

from msg_adapters._util import (
    check_action_range,
    check_n_actions,
    get_attr_path,
    import_message,
    to_int_actions,
)
from msg_adapters.errors import AdapterError
from msg_adapters.registry import register_action

__all__ = [
    "ActionAdapter",
    "Float32MultiArrayAction",
    "Float64MultiArrayAction",
    "Int32Action",
    "Int32MultiArrayAction",
    "Int64Action",
    "TwistTableAction",
]

_INT32_MAX = 2**31 - 1
_INT64_MAX = 2**63 - 1


class ActionAdapter:
    """Base class.  ``n_actions`` is a tuple with the number of actions of each group."""

    type_name: ClassVar[str] = ""
    adapter_name: ClassVar[str] = ""
    max_actions: ClassVar[int] = _INT64_MAX

    def __init__(self, *, n_actions: int | Sequence[int]) -> None:
        self.n_actions = check_n_actions(n_actions)
        too_big = [n for n in self.n_actions if n - 1 > self.max_actions]
        if too_big:
            raise AdapterError(f"{self.type_name}: n_actions {too_big} do not fit the message's integer type")

    @property
    def n_groups(self) -> int:
        return len(self.n_actions)

    def msg_type(self) -> type:
        """The ROS message class this adapter builds (imports the message package)."""
        return import_message(self.type_name)

    def validate(self, action: Any) -> np.ndarray:
        """``action`` as a checked int64 array of shape (n_groups,)."""
        arr = to_int_actions(action, self.n_groups, self.type_name)
        check_action_range(arr, self.n_actions, self.type_name)
        return arr

    def encode(self, action: Any) -> Any:
        raise NotImplementedError

    def decode(self, msg: Any) -> np.ndarray:
        raise AdapterError(f"{type(self).__name__} cannot turn a message back into actions")

    def __call__(self, action: Any) -> Any:
        return self.encode(action)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(n_actions={list(self.n_actions)})"


def _integral_values(values: Sequence[Any], what: str) -> np.ndarray:
    out = []
    for v in values:
        if isinstance(v, (bool, np.bool_)):
            raise AdapterError(f"{what}: action value {v!r} is a boolean")
        if isinstance(v, numbers.Integral):
            out.append(int(v))
            continue
        f = float(v)
        if not math.isfinite(f) or f != math.floor(f):
            raise AdapterError(f"{what}: action value {v!r} is not an integer")
        out.append(int(f))
    return np.asarray(out, dtype=np.int64)


# ------------------------------------------------------------------------------ single group
class _ScalarIntAction(ActionAdapter):
    def __init__(self, *, n_actions: int | Sequence[int]) -> None:
        super().__init__(n_actions=n_actions)
        if self.n_groups != 1:
            raise AdapterError(
                f"{self.type_name} carries one action group; got n_actions={list(self.n_actions)} "
                "(use a *_multi_array adapter for several groups)"
            )

    def encode(self, action: Any) -> Any:
        a = self.validate(action)
        return self.msg_type()(data=int(a[0]))

    def decode(self, msg: Any) -> np.ndarray:
        arr = _integral_values([get_attr_path(msg, "data", self.type_name)], self.type_name)
        check_action_range(arr, self.n_actions, self.type_name)
        return arr


@register_action("int32")
class Int32Action(_ScalarIntAction):
    """One action group <-> std_msgs/msg/Int32 (``data`` = the action index)."""

    type_name = "std_msgs/msg/Int32"
    max_actions = _INT32_MAX


@register_action("int64")
class Int64Action(_ScalarIntAction):
    """One action group <-> std_msgs/msg/Int64 (``data`` = the action index)."""

    type_name = "std_msgs/msg/Int64"


# ------------------------------------------------------------------------------ several groups
class _MultiArrayAction(ActionAdapter):
    value_type: ClassVar[type] = int

    def __init__(self, *, n_actions: int | Sequence[int], label: str = "actions") -> None:
        super().__init__(n_actions=n_actions)
        if not isinstance(label, str):
            raise AdapterError(f"option label must be a string, got {label!r}")
        self.label = label

    def encode(self, action: Any) -> Any:
        a = self.validate(action)
        msg = self.msg_type()()
        dim = import_message("std_msgs/msg/MultiArrayDimension")(
            label=self.label, size=self.n_groups, stride=self.n_groups
        )
        msg.layout.dim = [dim]
        msg.layout.data_offset = 0
        msg.data = [self.value_type(v) for v in a.tolist()]
        return msg

    def decode(self, msg: Any) -> np.ndarray:
        data = list(get_attr_path(msg, "data", self.type_name))
        offset = int(getattr(getattr(msg, "layout", None), "data_offset", 0) or 0)
        data = data[offset:]
        if len(data) != self.n_groups:
            raise AdapterError(f"{self.type_name}: expected {self.n_groups} action(s), got {len(data)}")
        arr = _integral_values(data, self.type_name)
        check_action_range(arr, self.n_actions, self.type_name)
        return arr


@register_action("int32_multi_array")
class Int32MultiArrayAction(_MultiArrayAction):
    """Several action groups <-> std_msgs/msg/Int32MultiArray (one entry per group)."""

    type_name = "std_msgs/msg/Int32MultiArray"
    max_actions = _INT32_MAX


@register_action("float32_multi_array")
class Float32MultiArrayAction(_MultiArrayAction):
    """Several action groups <-> std_msgs/msg/Float32MultiArray (indices as floats)."""

    type_name = "std_msgs/msg/Float32MultiArray"
    value_type = float
    max_actions = 2**24  # float32 represents every integer up to 2**24 exactly


@register_action("float64_multi_array")
class Float64MultiArrayAction(_MultiArrayAction):
    """Several action groups <-> std_msgs/msg/Float64MultiArray (indices as floats)."""

    type_name = "std_msgs/msg/Float64MultiArray"
    value_type = float
    max_actions = 2**53


# ------------------------------------------------------------------------------ Twist table
TWIST_FIELDS = tuple(f"{p}.{a}" for p in ("linear", "angular") for a in ("x", "y", "z"))


@register_action("twist_table")
class TwistTableAction(ActionAdapter):
    """One action group <-> geometry_msgs/msg/Twist, from a table of discrete commands.

    ``table``: one row per action; ``fields``: which Twist fields the columns set (default
    ``["linear.x", "angular.z"]``); the other fields are 0.  ``n_actions`` is ``len(table)`` and
    may be given to cross-check the table.  :meth:`decode` finds the row a Twist matches
    (within ``atol``), else AdapterError.
    """

    type_name = "geometry_msgs/msg/Twist"

    def __init__(
        self,
        *,
        table: Sequence[Sequence[float]],
        fields: Sequence[str] = ("linear.x", "angular.z"),
        n_actions: int | None = None,
        atol: float = 1e-9,
    ) -> None:
        fields = [fields] if isinstance(fields, str) else list(fields)
        bad = [f for f in fields if f not in TWIST_FIELDS]
        if not fields or bad or len(set(fields)) != len(fields):
            raise AdapterError(
                f"option fields must be distinct entries of {list(TWIST_FIELDS)}, got {fields!r}"
            )
        try:
            rows = np.asarray(table, dtype=np.float64)
        except (TypeError, ValueError):
            raise AdapterError("option table must be a list of equal-length rows of numbers") from None
        if rows.ndim == 1 and len(fields) == 1 and rows.size:
            rows = rows.reshape(-1, 1)
        if rows.ndim != 2 or rows.shape[0] == 0 or rows.shape[1] != len(fields):
            raise AdapterError(
                f"option table must have one row per action and {len(fields)} column(s) ({fields}); "
                f"got shape {rows.shape}"
            )
        if not np.isfinite(rows).all():
            raise AdapterError("option table contains NaN or inf")
        if n_actions is not None and check_n_actions(n_actions) != (rows.shape[0],):
            raise AdapterError(
                f"option n_actions={n_actions!r} disagrees with the table's {rows.shape[0]} rows"
            )
        super().__init__(n_actions=rows.shape[0])
        self.table = rows
        self.fields = fields
        self.atol = float(atol)

    def command(self, action: Any) -> dict[str, float]:
        """The Twist fields set by ``action`` (validated), e.g. ``{"linear.x": 0.2, "angular.z": 0.0}``."""
        a = int(self.validate(action)[0])
        return dict(zip(self.fields, self.table[a].tolist(), strict=True))

    def encode(self, action: Any) -> Any:
        cmd = self.command(action)
        msg = self.msg_type()()
        for f, v in cmd.items():
            part, axis = f.split(".")
            setattr(getattr(msg, part), axis, float(v))
        return msg

    def decode(self, msg: Any) -> np.ndarray:
        values = {}
        for f in TWIST_FIELDS:
            part, axis = f.split(".")
            values[f] = float(getattr(get_attr_path(msg, part, self.type_name), axis))
        others = [f for f in TWIST_FIELDS if f not in self.fields and abs(values[f]) > self.atol]
        if not others:
            vec = np.asarray([values[f] for f in self.fields])
            hits = np.flatnonzero(np.all(np.abs(self.table - vec) <= self.atol, axis=1))
            if hits.size:
                return np.asarray([int(hits[0])], dtype=np.int64)
        raise AdapterError(f"{self.type_name}: {values} matches no row of the command table")
