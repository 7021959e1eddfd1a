"""The names of the observation dimensions, so a bound on the wrong dimension is visible.

``env_bridge`` announces them in ``env_info`` and its start log; the clustering node lists each
beside the bounds eq. 1 maps to [0, 1]; ``feast-rl show`` prints them for a preset.  A robot's
come from its adapters (``/joint_states:pole_hinge.velocity``), a gymnasium env's from the
table below (its documented order).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

GYM_NAMES: dict[str, list[str]] = {
    "CartPole-v1": ["cart.position", "cart.velocity", "pole.angle", "pole.angular_velocity"],
    "Acrobot-v1": ["cos(theta1)", "sin(theta1)", "cos(theta2)", "sin(theta2)", "theta1.velocity",
                   "theta2.velocity"],
    "MountainCar-v0": ["car.position", "car.velocity"],
}


def gym_names(env_id: str, dim: int) -> list[str]:
    names = GYM_NAMES.get(env_id)
    return names if names is not None and len(names) == dim else [f"x[{i}]" for i in range(dim)]


def robot_names(bridge: Any) -> list[str] | None:
    """The dimensions a ``source: topics`` bridge assembles (built from the adapters alone)."""
    import msg_adapters as ma

    adapters = {}
    for spec in bridge.observation_specs():
        opts = {k: v for k, v in spec.items() if k not in ("topic", "adapter")}
        adapters[spec["topic"]] = ma.build_observation_adapter(spec["adapter"], **opts)
    return ma.ObservationAssembler(adapters).names


def describe(names: Sequence[str] | None, low: Sequence[float] | None,
             high: Sequence[float] | None, dim: int) -> list[str]:
    """``x[i] name in [low, high]`` for every dimension (``unscaled`` without bounds)."""
    names = list(names) if names else [f"x[{i}]" for i in range(dim)]
    out = []
    for i in range(dim):
        where = f"in [{low[i]:g}, {high[i]:g}]" if low and high else "unscaled"
        label = names[i] if names[i] != f"x[{i}]" else ""
        out.append(f"x[{i}] {label} {where}".replace("  ", " "))
    return out
