"""Exceptions raised by the message adapters.

``AdapterError`` (a ``ValueError``) covers everything about a message or an option that an adapter
rejects: a missing or out-of-range field, a NaN/inf value, a wrong length, an action outside its
group's range, an unknown option.  ``UnknownAdapterError`` (a ``KeyError``) is raised by the registry
for a name it does not know, and lists the names it does know.  ``MessagePackageMissing`` (an
``ImportError``) is raised only when an adapter is *used* and the ROS message package it needs is
not importable: importing ``msg_adapters`` itself never needs a message package.
"""

from __future__ import annotations

from collections.abc import Iterable


class AdapterError(ValueError):
    """A message, an action or an adapter option was rejected."""


class UnknownAdapterError(KeyError):
    """No adapter is registered under the requested name."""

    def __init__(self, kind: str, name: str, known: Iterable[str]) -> None:
        self.kind = kind
        self.name = name
        self.known = sorted(known)
        super().__init__(name)

    def __str__(self) -> str:  # KeyError would show the repr of its argument only
        known = ", ".join(self.known) if self.known else "(none registered)"
        return f"unknown {self.kind} adapter {self.name!r}; known {self.kind} adapters: {known}"


class MessagePackageMissing(ImportError):
    """The ROS message package an adapter needs cannot be imported."""
