"""The paper's learner in plain numpy (no ROS): one module per idea.

=====================  ==================================================================
module                 paper
=====================  ==================================================================
``clustering``         section 2.1, eqs. 1-6: distances, eligibility, WTA, threshold opening
``modulation``         eqs. 13-14: TD-error modulation through neuron traces
``actor_critic``       section 2.2, eqs. 7-12: action selection, traces, TD error, updates
``schedules``          Table 3: eta, theta_open and epsilon decay
``hyper``              the named settings record every compiled kernel reads
``stages``             the two stages with explicit state (clustering; actor-critic)
``agent``              Fig. 6: the stages composed in one compiled step, batched over agents
``state_checks``       a loaded state's types, finiteness and index ranges
``checkpoint``         versioned, atomic ``.npz`` state files (no pickle)
=====================  ==================================================================
"""

from importlib import import_module
from typing import Any

_WHERE = {"ActorCriticConfig": "actor_critic", "ActorCriticStage": "agent", "Agent": "agent",
          "ClusteringConfig": "clustering", "ClusteringStage": "agent"}
__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    """The learner's classes, imported when first asked for (PEP 562): a module that needs only
    the file format (``checkpoint``) or the settings does not load the compiler (numba)."""
    if name in _WHERE:
        return getattr(import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
