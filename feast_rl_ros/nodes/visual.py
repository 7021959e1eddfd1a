"""Layer state and RViz markers of the clustering node (filled in below)."""

from __future__ import annotations

from typing import Any


class StatePublisher:
    def __init__(self, node: Any) -> None:
        self.node = node
