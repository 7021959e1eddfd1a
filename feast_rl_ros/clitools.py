"""What the ``feast-rl`` commands share: checked arguments, output folders checked before any
work, and signals that stop a run cleanly (a partial run is written and can be resumed)."""

from __future__ import annotations

import argparse
import os
import signal
import threading
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from .config import PresetError
from .params_file import Value

MAX_SEEDS = 10_000
MAX_EPISODES = 10**8


def checked_env(cfg: Any) -> Any:
    """``make_env(cfg)``, with any failure to make it (an unknown id, a module that cannot be
    imported) a one-line :class:`~feast_rl_ros.core.params.ParamError`, not a traceback."""
    from .core.params import ParamError, clip
    from .envs import make_env

    try:
        return make_env(cfg)
    except ParamError:
        raise
    except Exception as exc:
        raise ParamError(f"'env_id': cannot make {cfg.env_id!r} ({type(exc).__name__}:"
                         f" {clip(str(exc).splitlines()[0] if str(exc) else '', 160)})") from None


def bounded_int(low: int, high: int) -> Any:
    """An argparse type: an integer in ``[low, high]``, else a one-line usage error."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if not low <= v <= high:
            raise argparse.ArgumentTypeError(f"{v} is outside [{low}, {high}]")
        return v
    return parse


def seed_overrides(seed: int, sections: tuple[str, ...] = ("env_bridge", "clustering",
                                                            "actor_critic")
                   ) -> dict[str, dict[str, Value]]:
    """``--seed S`` as an override of every node's ``seed`` (it wins over the file)."""
    return {s: {"seed": Value(int(seed), f"--seed {seed}")} for s in sections}


def merge(*parts: dict[str, dict[str, Value]]) -> dict[str, dict[str, Value]]:
    out: dict[str, dict[str, Value]] = {}
    for p in parts:
        for sec, vals in p.items():
            out.setdefault(sec, {}).update(vals)
    return out


def prepare_out(out: Path, resume: bool = False, force: bool = False,
                marker: str = "episodes.csv") -> None:
    """Check ``out`` before any work: a folder that can be written, and no finished run in it
    unless ``resume`` (continue it) or ``force`` (replace it)."""
    if out.exists() and not out.is_dir():
        raise PresetError(f"--out {out}: is a file, not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write-test-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise PresetError(f"--out {out}: cannot write there ({exc.strerror or exc})") from None
    if (out / marker).exists() and not (resume or force):
        raise PresetError(f"--out {out}: holds a run already ({marker}); --resume continues it,"
                          " --force replaces it")


class StopOnSignal:
    """Within the block, SIGINT and SIGTERM set :attr:`event` (training stops at its next look
    and the partial run is written); a second signal interrupts at once."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signum: int | None = None
        self._old: dict[int, Any] = {}

    def _handler(self, signum: int, frame: Any) -> None:
        if self.event.is_set():
            raise KeyboardInterrupt
        self.signum = signum
        self.event.set()

    def __enter__(self) -> StopOnSignal:
        for s in (signal.SIGINT, signal.SIGTERM):
            self._old[s] = signal.signal(s, self._handler)
        return self

    def __exit__(self, kind: type | None, exc: BaseException | None, tb: TracebackType | None
                 ) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)

    @property
    def exit_code(self) -> int:
        return 128 + int(self.signum or signal.SIGINT)


def state_warnings(states: list[tuple[dict[str, np.ndarray], dict[str, Any]]],
                   seeds: list[int], limit: float = 1e9) -> list[str]:
    """A line per seed whose learned state is not finite or has run away (|value| > ``limit``):
    legal settings can diverge (e.g. critic_lr 10 with gamma 1)."""
    out = []
    for seed, (arrays, _) in zip(seeds, states, strict=False):
        for key in ("ac.w_v", "ac.w_a"):
            a = arrays.get(key)
            if a is None:
                continue
            if not np.isfinite(a).all():
                out.append(f"seed {seed}: '{key}' is not finite: the learner diverged")
            elif a.size and float(np.abs(a).max()) > limit:
                out.append(f"seed {seed}: max |{key}| = {float(np.abs(a).max()):.3g} > {limit:g}:"
                           " the critic or actor diverged (lower critic_lr, actor_lr or gamma)")
    return out
