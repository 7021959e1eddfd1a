"""Name -> adapter-class registries for observation, reward and action adapters.

Adapters register themselves with a decorator::

    @register_observation("joint_state")
    class JointStateObservation(ObservationAdapter): ...

and are looked up by that name, or by the ROS type name they handle when exactly one adapter of
that kind handles it (``"sensor_msgs/msg/JointState"``)::

    cls = get_observation_adapter("joint_state")
    adapter = build_observation_adapter("joint_state", joints=["j1", "j2"], fields=["position"])

An unknown name raises :class:`~msg_adapters.errors.UnknownAdapterError` (a ``KeyError``) that
lists the known names; an unknown option raises :class:`~msg_adapters.errors.AdapterError`
listing the options the adapter accepts.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Iterator
from typing import Any, TypeVar

from msg_adapters.errors import AdapterError, UnknownAdapterError

T = TypeVar("T", bound=type)


def accepted_options(cls: type) -> list[str] | None:
    """Keyword options of ``cls(...)``, following ``**kwargs`` up the MRO (None if open-ended)."""
    names: list[str] = []
    for klass in cls.__mro__:
        init = klass.__dict__.get("__init__")
        if init is None:
            continue
        if klass is object:
            return names
        params = inspect.signature(init).parameters.values()
        names.extend(p.name for p in params if p.kind is inspect.Parameter.KEYWORD_ONLY)
        if not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params):
            return names
    return None


class Registry:
    """One kind of adapter ("observation", "reward" or "action"), by name."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._by_name: dict[str, type] = {}

    def register(self, name: str) -> Callable[[T], T]:
        """Class decorator registering the class under ``name`` (names are unique per kind)."""
        if not isinstance(name, str) or not name:
            raise ValueError(f"{self.kind} adapter name must be a non-empty string, got {name!r}")

        def deco(cls: T) -> T:
            old = self._by_name.get(name)
            if old is not None and old is not cls:
                raise ValueError(f"{self.kind} adapter {name!r} is already registered ({old.__qualname__})")
            self._by_name[name] = cls
            if not getattr(cls, "adapter_name", None):
                cls.adapter_name = name
            return cls

        return deco

    def unregister(self, name: str) -> None:
        """Remove ``name`` (mainly for tests and plug-ins that replace an adapter)."""
        self._by_name.pop(name, None)

    def get(self, name: str) -> type:
        """The adapter class registered as ``name`` (or handling ROS type ``name``)."""
        cls = self._by_name.get(name)
        if cls is not None:
            return cls
        by_type = [c for c in self._by_name.values() if getattr(c, "type_name", None) == name]
        if len(by_type) == 1:
            return by_type[0]
        raise UnknownAdapterError(self.kind, name, self._by_name)

    def build(self, name: str, **options: Any) -> Any:
        """Instantiate the adapter ``name`` with keyword ``options`` (checked against its signature)."""
        cls = self.get(name)
        accepted = accepted_options(cls)
        if accepted is not None:
            unknown = sorted(set(options) - set(accepted))
            if unknown:
                raise AdapterError(
                    f"{self.kind} adapter {name!r} got unknown option(s) {unknown}; "
                    f"accepted options: {sorted(accepted)}"
                )
        return cls(**options)

    def names(self) -> list[str]:
        return sorted(self._by_name)

    def __contains__(self, name: object) -> bool:
        return name in self._by_name

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())


OBSERVATIONS = Registry("observation")
REWARDS = Registry("reward")
ACTIONS = Registry("action")


def register_observation(name: str) -> Callable[[T], T]:
    """Decorator: register an observation adapter class (message -> 1-D float64 array)."""
    return OBSERVATIONS.register(name)


def register_reward(name: str) -> Callable[[T], T]:
    """Decorator: register a reward adapter class (message -> float)."""
    return REWARDS.register(name)


def register_action(name: str) -> Callable[[T], T]:
    """Decorator: register an action adapter class (int action(s) <-> message)."""
    return ACTIONS.register(name)


def get_observation_adapter(name: str) -> type:
    """Observation adapter class by name; ``UnknownAdapterError`` lists the known names."""
    return OBSERVATIONS.get(name)


def get_reward_adapter(name: str) -> type:
    """Reward adapter class by name; ``UnknownAdapterError`` lists the known names."""
    return REWARDS.get(name)


def get_action_adapter(name: str) -> type:
    """Action adapter class by name; ``UnknownAdapterError`` lists the known names."""
    return ACTIONS.get(name)


def build_observation_adapter(name: str, **options: Any) -> Any:
    """A configured observation adapter instance."""
    return OBSERVATIONS.build(name, **options)


def build_reward_adapter(name: str, **options: Any) -> Any:
    """A configured reward adapter instance."""
    return REWARDS.build(name, **options)


def build_action_adapter(name: str, **options: Any) -> Any:
    """A configured action adapter instance."""
    return ACTIONS.build(name, **options)


def available() -> dict[str, list[str]]:
    """Registered adapter names by kind: ``{"observation": [...], "reward": [...], "action": [...]}``."""
    return {r.kind: r.names() for r in (OBSERVATIONS, REWARDS, ACTIONS)}
