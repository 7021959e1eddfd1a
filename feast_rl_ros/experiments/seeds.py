"""Which seeds chose what, and the blocks of seeds kept for reporting.

A number reported on the seeds it was chosen on is optimistic (the winner's curse: CartPole's
best tuning trial scored 484 on its seeds and 189 on others).  Every seed of this project belongs
to one block, named here, and every choice (a reading, a tuned value, a factorial cell) is made on
its own block.  A block that took part in a decision is spent for reporting that decision.

Two blocks are refused by :func:`check_selection`, so no tuning, validation, reading or factorial
ever chooses on them: :data:`HELD_OUT` (1000-1029), the old reporting block, which the
``td_readings`` adoption of ``td_timing: before`` for ``cart_pole`` and ``acrobot_single_layer``
did look at (issue 11: a reading was adopted only if it won there), so for those two presets it
is no longer unseen; and :data:`REPORTING` (2000-2029), opened after that, which no choice has
seen.  The readings screen chooses on its own blocks and reports its outcome on
:data:`REPORTING`.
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
    "screen": (200, 30, "the readings screen (`feast-rl experiment readings_screen`): which cells"
               " to confirm"),
    "confirmation": (300, 30, "the readings screen's confirmation: its best cells against the"
                     " preset; a reading is adopted only if significantly better here"),
    "robot_settings": (400, 20, "the robot example's learner settings, on an in-process proxy"
                       " (`bench/tools/robot_settings.py`); bench_robot reports on its own"
                       " seeds"),
    "held_out": (1000, 30, "reporting, but it took part in one adoption: td_timing before with"
                 " td_trace_floor 0.5 for cart_pole and acrobot_single_layer was adopted because"
                 " it won here (`experiment td_readings`, issue 11)"),
    "reporting": (2000, 30, "nothing: reporting only (opened when the held-out block had taken"
                  " part in an adoption)"),
}
"""Each block's first seed, size and what was chosen on it."""


def seed_range(first: int, count: int) -> range:
    return range(int(first), int(first) + int(count))


HELD_OUT = seed_range(*BLOCKS["held_out"][:2])
"""Seeds 1000-1029: the headline numbers up to issue 17; refused for any choice."""
REPORTING = seed_range(*BLOCKS["reporting"][:2])
"""Seeds 2000-2029: reporting only, never seen by a choice."""
REFUSED = {"held_out": HELD_OUT, "reporting": REPORTING}
"""The blocks :func:`check_selection` refuses for anything that chooses."""


class HeldOutError(ValueError):
    """A choice (tuning, validation, a reading, a factorial cell) asked for reporting seeds."""


def check_selection(seeds: Iterable[int], purpose: str) -> None:
    """Refuse the seeds of a reporting block (:data:`REFUSED`) for ``purpose`` (anything that
    selects a setting)."""
    seeds = set(seeds)
    for name, block in REFUSED.items():
        bad = sorted(seeds & set(block))
        if bad:
            what = "held-out" if name == "held_out" else "reporting"
            raise HeldOutError(f"{purpose} would use {what} seeds {bad[0]}-{bad[-1]}: seeds"
                               f" {block.start}-{block.stop - 1} are kept for reporting only"
                               " (see feast_rl_ros/experiments/seeds.py)")


def reporting_name(first: int) -> str:
    """``"held out"``, ``"reporting"`` or ``""``: what a block starting at ``first`` is for."""
    if first in HELD_OUT:
        return "held out"
    if first in REPORTING:
        return "reporting"
    return ""


def describe(first: int, count: int) -> str:
    """``"seeds 1000-1029 (held out)"`` and the like, for tables."""
    last = first + count - 1
    where = reporting_name(first) or next(
        (name for name, (f, n, _) in BLOCKS.items() if name not in REFUSED and f <= first
         and last < f + n), "")
    return f"seeds {first}-{last}" + (f" ({where})" if where else "")
