"""Reward adapters: std_msgs/msg/Float32, Float64, Int32 or Int64 -> a Python float.

::

    reward = Float64Reward(scale=0.1)
    r = reward(msg)            # float; NaN/inf -> AdapterError

Options: ``scale`` (multiplier, default 1.0), ``offset`` (added after scaling, default 0.0),
``nonfinite`` = ``"raise"`` (default) or ``"zero"``.  Nothing here imports rclpy.
"""

from __future__ import annotations

import math
import numbers
from typing import Any, ClassVar

from msg_adapters._util import check_choice, get_attr_path, import_message
from msg_adapters.errors import AdapterError
from msg_adapters.registry import register_reward

__all__ = ["Float32Reward", "Float64Reward", "Int32Reward", "Int64Reward", "RewardAdapter"]


class RewardAdapter:
    """Base class for scalar reward messages with a ``data`` field."""

    type_name: ClassVar[str] = ""
    adapter_name: ClassVar[str] = ""

    def __init__(self, *, scale: float = 1.0, offset: float = 0.0, nonfinite: str = "raise") -> None:
        for name, v in (("scale", scale), ("offset", offset)):
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
                raise AdapterError(f"option {name} must be a finite number, got {v!r}")
        self.scale = float(scale)
        self.offset = float(offset)
        self.nonfinite = check_choice("nonfinite", nonfinite, ("raise", "zero"))

    def msg_type(self) -> type:
        """The ROS message class this adapter reads (imports the message package)."""
        return import_message(self.type_name)

    def __call__(self, msg: Any) -> float:
        raw = get_attr_path(msg, "data", self.type_name)
        try:
            value = float(raw)
        except (TypeError, ValueError):
            raise AdapterError(f"{self.type_name}: data={raw!r} is not a number") from None
        if not math.isfinite(value):
            if self.nonfinite == "raise":
                raise AdapterError(f"{self.type_name}: non-finite reward {value}")
            value = 0.0
        return self.scale * value + self.offset

    def __repr__(self) -> str:
        return f"{type(self).__name__}(scale={self.scale}, offset={self.offset})"


@register_reward("float32")
class Float32Reward(RewardAdapter):
    """std_msgs/msg/Float32 -> float."""

    type_name = "std_msgs/msg/Float32"


@register_reward("float64")
class Float64Reward(RewardAdapter):
    """std_msgs/msg/Float64 -> float."""

    type_name = "std_msgs/msg/Float64"


@register_reward("int32")
class Int32Reward(RewardAdapter):
    """std_msgs/msg/Int32 -> float."""

    type_name = "std_msgs/msg/Int32"


@register_reward("int64")
class Int64Reward(RewardAdapter):
    """std_msgs/msg/Int64 -> float."""

    type_name = "std_msgs/msg/Int64"
