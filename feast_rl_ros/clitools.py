"""What the ``feast-rl`` commands share: checked arguments, output folders checked (and locked)
before any work, and signals that stop a run cleanly (a partial run is written and can be
resumed)."""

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
from .core.params import clip
from .params_file import Value

MAX_SEEDS = 10_000
MAX_EPISODES = 10**8
SAVE_EVERY = 60.0
"""Default seconds between two saves of ``feast-rl train`` (``--save-every``)."""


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


def _bounded(kind: type, low: float, high: float) -> Any:
    """An argparse type: a ``kind`` (int or float) in ``[low, high]``, else a one-line usage
    error."""
    name = "an integer" if kind is int else "a number"

    def parse(text: str) -> Any:
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {name}") from None
        if not low <= v <= high:  # NaN fails this too
            raise argparse.ArgumentTypeError(f"{v} is outside [{low:g}, {high:g}]" if kind is float
                                             else f"{v} is outside [{low}, {high}]")
        return v
    return parse


def bounded_int(low: int, high: int) -> Any:
    """An argparse type: an integer in ``[low, high]``, else a one-line usage error."""
    return _bounded(int, low, high)


def bounded_float(low: float, high: float) -> Any:
    """An argparse type: a finite number in ``[low, high]``, else a one-line usage error."""
    return _bounded(float, low, high)


NAMESPACE_MAX = 200


def check_namespace(text: str) -> str:
    """A ROS namespace as ``--namespace`` takes it, normalized (``agent1`` -> ``/agent1``, empty
    -> ``/``), or a :class:`ValueError` saying which rule it breaks: tokens of letters, digits and
    underscores separated by single ``/``, none starting with a digit; no ``..``, ``~`` or
    ``{}`` substitutions (ROS's rules for a node's namespace)."""
    import re

    if len(text) > NAMESPACE_MAX:
        raise ValueError(f"{clip(text, 40)!r} has {len(text)} characters; at most {NAMESPACE_MAX}")
    body = text[1:] if text.startswith("/") else text
    if body == "":
        return "/"
    for tok in body.split("/"):
        if tok == "":
            raise ValueError(f"{clip(text, 60)!r} has an empty name between two '/' (or a '/' at"
                             " the end)")
        if tok in (".", ".."):
            raise ValueError(f"{clip(text, 60)!r}: '{tok}' is not a name (a namespace is not a"
                             " path)")
        if "~" in tok or "{" in tok or "}" in tok:
            raise ValueError(f"{clip(text, 60)!r}: '~' and '{{}}' substitutions are not taken here")
        if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", tok):
            first = "starts with a digit" if tok[:1].isdigit() else \
                "holds characters other than letters, digits and '_'"
            raise ValueError(f"{clip(text, 60)!r}: the name {clip(tok, 40)!r} {first}")
    return "/" + body


def namespace_arg(text: str) -> str:
    """An argparse type: :func:`check_namespace`, its error a one-line usage error."""
    try:
        return check_namespace(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def checked_workers(n: int, option: str = "--workers") -> int:
    """``n`` worker processes, if the machine holds them (cores and free memory,
    :func:`~feast_rl_ros.experiments.parallel.worker_limit`); else a one-line error saying why."""
    from .experiments.parallel import worker_limit

    if n <= 1:
        return max(n, 1)
    limit, why = worker_limit()
    if n > limit:
        raise PresetError(f"{option} {n}: this machine holds at most {limit} ({why})")
    return n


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
    if os.path.lexists(out) and not out.is_dir():
        from .files import describe

        raise PresetError(f"--out {out}: {describe(out)}, not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write-test-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise PresetError(f"--out {out}: cannot write there ({exc.strerror or exc})") from None
    lock_run_dir(out)
    if (out / marker).exists() and not (resume or force):
        raise PresetError(f"--out {out}: holds a run already ({marker}); --resume continues it,"
                          " --force replaces it")


LOCK_FILE = ".lock"
_HELD: dict[str, int] = {}  # run directory -> the descriptor of its lock, held until exit


def lock_run_dir(out: Path) -> None:
    """Make this process the one writer of the run directory ``out`` until it exits: an
    exclusive ``flock`` on ``out/.lock``, which names the holder (pid and command).  A second
    writer is refused, naming the first; a lock left by a dead process is no lock (the kernel
    drops it with the process), so it never blocks.  Leftovers of a save that was killed
    (``.pending-*`` folders, ``*.tmp`` files) are removed once the lock is held."""
    import fcntl
    import shlex
    import shutil
    import sys

    key = str(out.resolve())
    if key in _HELD:
        return
    path = out / LOCK_FILE
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | os.O_NOFOLLOW, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.pread(fd, 400, 0).decode(errors="replace").strip() or "a process"
        os.close(fd)
        raise PresetError(f"--out {out}: in use by another process ({clip(holder, 300)}); wait"
                          " for it to end, or choose another --out") from None
    except OSError:  # a file system without locks: go on unlocked, as before
        os.close(fd)
        return
    cmd = " ".join(shlex.quote(a) for a in ["feast-rl", *sys.argv[1:]])
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"pid {os.getpid()}: {clip(cmd, 300)}\n".encode(), 0)
    _HELD[key] = fd
    for stale in [*out.glob(".pending-*"), *out.glob("checkpoints/.*.tmp")]:
        if stale.is_dir():
            shutil.rmtree(stale, ignore_errors=True)
        else:
            stale.unlink(missing_ok=True)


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
