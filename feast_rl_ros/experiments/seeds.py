"""Which seeds chose what, and the block of seeds that no choice ever sees.

A number reported on the seeds it was chosen on is optimistic (the winner's curse: CartPole's
best tuning trial scored 484 on its seeds and 189 on others).  Every seed of this project belongs
to one block, named here, and every choice (a reading, a tuned value, a factorial cell) is made on
its own block.  :data:`HELD_OUT` is used only to report: :func:`check_selection` refuses it for
anything that chooses, and every headline number of the README and ``docs/results.md`` is
measured on it, beside the seeds that chose.
"""

from __future__ import annotations

from collections.abc import Iterable

BLOCKS: dict[str, tuple[int, int, str]] = {
    # name: (first seed, count, what chose on it)
    "tuning": (0, 3, "Optuna trials (`feast-rl tune`, 3 seeds per trial)"),
    "readings": (0, 5, "the readings tables (`feast-rl readings`, 3-5 seeds)"),
    "paper": (0, 30, "the paper's protocol: curves (seeds 0-9), ablations and eta_td sweep"
              " (0-29); the CartPole readings and the Acrobot tuning overlap it"),
    "validation": (10, 10, "choice of a tuned configuration and of CartPole's eta_td decay"),
    "test": (20, 10, "test of the validated choice against the preset"),
    "factorial": (100, 30, "the eqs. 13-14 factorial (`feast-rl experiment td_readings`)"),
    "held_out": (1000, 30, "nothing: reporting only"),
}
"""Each block's first seed, size and what was chosen on it."""

HELD_OUT = range(BLOCKS["held_out"][0], BLOCKS["held_out"][0] + BLOCKS["held_out"][1])
"""Seeds 1000-1029: every headline number, never a choice."""


class HeldOutError(ValueError):
    """A choice (tuning, validation, a reading, a factorial cell) asked for held-out seeds."""


def seed_range(first: int, count: int) -> range:
    return range(int(first), int(first) + int(count))


def check_selection(seeds: Iterable[int], purpose: str) -> None:
    """Refuse held-out seeds for ``purpose`` (anything that selects a setting)."""
    bad = sorted(set(seeds) & set(HELD_OUT))
    if bad:
        raise HeldOutError(f"{purpose} would use held-out seeds {bad[0]}-{bad[-1]}: seeds"
                           f" {HELD_OUT.start}-{HELD_OUT.stop - 1} are kept for reporting only"
                           " (see feast_rl_ros/experiments/seeds.py)")


def describe(first: int, count: int) -> str:
    """``"seeds 1000-1029 (held out)"`` and the like, for tables."""
    last = first + count - 1
    where = "held out" if first in HELD_OUT else next(
        (name for name, (f, n, _) in BLOCKS.items() if name != "held_out" and f <= first
         and last < f + n), "")
    return f"seeds {first}-{last}" + (f" ({where})" if where else "")
