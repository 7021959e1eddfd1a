"""Versioned, atomic, pickle-free state files (``.npz``).

A checkpoint is a numpy ``.npz`` archive of named arrays plus one JSON document (``__meta__``,
stored as a unicode scalar array) holding the format version, the settings, RNG states and a
SHA-256 checksum of every array and (from version 2) of the metadata itself.  It is written to
a temporary file in the same directory, flushed with ``fsync`` and renamed over the target, so a
crash leaves either the old or the new file, never half of one; the previous file is kept as
``<name>.prev.npz``.

Loading trusts nothing in the file: only a regular file of at most :data:`MAX_BYTES` is opened,
the archive's members are sized from its directory before any is read (a small file holding a
huge compressed member is refused unread), nothing is unpickled (``allow_pickle=False``), the
version and the checksum are checked, and every metadata field this package reads is checked
for its type and range (:func:`check_meta`; a forger can recompute a checksum).  Every problem
is one :class:`CheckpointError` line.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import tempfile
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..files import open_regular

if TYPE_CHECKING:  # the file format needs no learner (env_bridge reads and writes files too,
    # and starts without compiling anything)
    from .agent import ActorCriticStage, Agent, ClusteringStage

FORMAT = "feast_rl_ros.checkpoint"
VERSION = 2
READS = (1, 2)
"""Versions this code reads: 1 (the checksum covers the arrays; the metadata is checked field by
field only) and 2 (the checksum covers the metadata too)."""
MAX_BYTES = 256 * 1024**2
"""The largest checkpoint read, on disk and unpacked (a seed's agent takes ~100 kB)."""
MAX_MEMBERS = 1000


class CheckpointError(ValueError):
    """A checkpoint that is missing, truncated, corrupted, of another version or another shape."""


def _digest(arrays: dict[str, np.ndarray], meta: dict[str, Any] | None = None) -> str:
    """SHA-256 of the arrays (names, types, shapes, bytes) and, from version 2, of the metadata
    (its JSON with sorted keys, without the checksum itself)."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(name.encode())
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.reshape(-1).view(np.uint8) if a.dtype.itemsize else a.tobytes())  # no copy
    if meta is not None:
        h.update(b"__meta__")
        h.update(json.dumps({k: v for k, v in meta.items() if k != "sha256"}, sort_keys=True
                            ).encode())
    return h.hexdigest()


def save_arrays(path: str | os.PathLike, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> Path:
    """Atomically write ``arrays`` and the JSON-able ``meta`` to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = json.loads(json.dumps({**meta, "format": FORMAT, "version": VERSION}))  # as read back
    doc["sha256"] = _digest(arrays, doc)
    payload = {k: np.asarray(v) for k, v in arrays.items()}
    payload["__meta__"] = np.array(json.dumps(doc))
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **payload)
            fh.flush()
            os.fsync(fh.fileno())
        _rotate(path)
        os.replace(tmp, path)
        _GOOD[str(path)] = _identity(path)
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def install(written: str | os.PathLike, path: str | os.PathLike) -> Path:
    """Move a checkpoint written by :func:`save_arrays` elsewhere on the same file system to
    ``path`` (keeping the current one as the previous, as a save does): a rename, so it needs no
    space and is atomic."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    _rotate(path)
    os.replace(written, path)
    _GOOD[str(path)] = _identity(path)
    return path


def previous(path: str | os.PathLike) -> Path:
    """Where the file before the last save of ``path`` is kept."""
    path = Path(path)
    return path.with_name(path.stem + ".prev.npz")


def exists(path: str | os.PathLike) -> bool:
    """Something is at ``path`` (or its previous file is there) to resume from: loading it then
    says what is wrong with anything that is not a good checkpoint (a directory, a FIFO, ...),
    rather than a fresh start hiding it."""
    return os.path.lexists(path) or previous(path).is_file()


_GOOD: dict[str, tuple[int, int, int]] = {}  # path -> (inode, mtime, size) of a file known good


def _identity(path: Path) -> tuple[int, int, int]:
    st = path.stat()
    return st.st_ino, st.st_mtime_ns, st.st_size


def _rotate(path: Path) -> None:
    """Keep the current file as the previous one, if it is a good checkpoint: a damaged file
    never replaces the last good one.  Hard-linked, so ``path`` exists at every moment.  A file
    this process wrote (and nobody changed since) is known good; any other is verified."""
    if not path.is_file():
        return
    if _GOOD.get(str(path)) != _identity(path):
        try:
            load_arrays(path)
        except CheckpointError:
            return
    prev = previous(path)
    link = prev.with_name(f".{prev.name}.{os.getpid()}.tmp")
    try:
        os.link(path, link)
    except OSError:  # no hard links on this file system: copy
        import shutil

        shutil.copy2(path, link)
    os.replace(link, prev)


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    """The arrays of an ``.npz`` file, each member's unpacked size checked from the archive's
    directory before anything is unpacked (reading a member never goes past its stated size)."""
    what = "feast_rl_ros checkpoint (.npz)"
    with open_regular(path, MAX_BYTES, CheckpointError, what) as fh:
        try:
            with zipfile.ZipFile(fh) as zf:
                infos = zf.infolist()
                total = sum(i.file_size for i in infos)
                if len(infos) > MAX_MEMBERS or total > MAX_BYTES:
                    raise CheckpointError(f"{path}: {len(infos)} arrays of {total:,} bytes"
                                          f" unpacked; a checkpoint may hold at most {MAX_MEMBERS}"
                                          f" arrays of {MAX_BYTES:,} bytes")
                arrays: dict[str, np.ndarray] = {}
                for info in infos:
                    name = info.filename.removesuffix(".npy")
                    if name == info.filename or name in arrays:
                        raise CheckpointError(f"{path}: member {info.filename[:80]!r} is not one"
                                              " array of a checkpoint")
                    with zf.open(info) as member:
                        arrays[name] = np.lib.format.read_array(member, allow_pickle=False)
                return arrays
        except CheckpointError:
            raise
        except Exception as exc:  # zipfile / numpy raise many types for damaged files
            raise CheckpointError(f"{path}: unreadable or truncated checkpoint"
                                  f" ({type(exc).__name__}: {str(exc)[:160]})") from None


def load_arrays(path: str | os.PathLike) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read and verify a checkpoint; raises :class:`CheckpointError` with the reason."""
    path = Path(path)
    arrays = _read_npz(path)
    if "__meta__" not in arrays:
        raise CheckpointError(f"{path}: not a feast_rl_ros checkpoint (no metadata)")
    raw = arrays.pop("__meta__")
    if raw.shape != () or raw.dtype.kind != "U":
        raise CheckpointError(f"{path}: corrupted metadata (not one JSON text)")
    try:
        meta = json.loads(str(raw))
    except (ValueError, RecursionError) as exc:
        raise CheckpointError(f"{path}: corrupted metadata ({type(exc).__name__}:"
                              f" {str(exc)[:120]})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a feast_rl_ros checkpoint")
    version = meta.get("version")
    if version not in READS or isinstance(version, bool):
        raise CheckpointError(f"{path}: format version {str(version)[:20]}, this code reads"
                              f" {' and '.join(map(str, READS))}")
    if meta.get("sha256") != _digest(arrays, meta if version >= 2 else None):
        raise CheckpointError(f"{path}: checksum mismatch, the file is corrupted")
    check_meta(meta, arrays, path)
    return arrays, meta


def _is_int(v: Any, low: int = 0, high: int = 10**9) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and low <= v <= high


def _is_rng_state(v: Any) -> bool:
    """A numpy bit generator state (what ``rng.bit_generator.state`` gives), checked by setting
    it on a fresh generator."""
    if not isinstance(v, dict):
        return False
    try:
        np.random.PCG64().state = v
    except (TypeError, ValueError, KeyError, OverflowError):
        return False
    return True


def check_meta(meta: dict[str, Any], arrays: dict[str, np.ndarray], where: Any) -> None:
    """Every metadata field this package reads, by type and range (any of them may have been
    edited, and a checksum can be recomputed): the run's history (``lengths`` and ``returns``,
    as many as the episodes the arrays have learned), the RNG states, sizes and names."""
    def bad(field: str, why: str) -> CheckpointError:
        return CheckpointError(f"{where}: metadata field '{field}' {why}; the checkpoint was"
                               " edited or damaged")

    for key in ("batch", "obs_dim", "episode", "run"):
        if key in meta and meta[key] is not None and not _is_int(meta[key], 0, 2**63 - 1):
            raise bad(key, "is not a count")
    for key in ("kind", "env_id"):
        if key in meta and meta[key] is not None and not (
                isinstance(meta[key], str) and len(meta[key]) <= 200):
            raise bad(key, "is not a name")
    for key in ("clustering", "actor_critic"):
        if key in meta and not isinstance(meta[key], dict):
            raise bad(key, "is not a mapping of settings")
    if "interrupted" in meta and not isinstance(meta["interrupted"], bool):
        raise bad("interrupted", "is not true or false")
    if "rng" in meta:
        rng = meta["rng"]
        if not isinstance(rng, list) or not all(_is_rng_state(r) for r in rng) or (
                _is_int(meta.get("batch")) and len(rng) != meta["batch"]):
            raise bad("rng", "is not one generator state per agent")
    if meta.get("env_rng") is not None and not _is_rng_state(meta["env_rng"]):
        raise bad("env_rng", "is not a generator state")
    if "lengths" in meta or "returns" in meta:
        lengths, returns = meta.get("lengths"), meta.get("returns")
        if not isinstance(lengths, list) or not all(_is_int(n) for n in lengths):
            raise bad("lengths", "is not a list of episode lengths")
        if not isinstance(returns, list) or len(returns) != len(lengths) or not all(
                isinstance(r, (int, float)) and not isinstance(r, bool) and math.isfinite(r)
                for r in returns):
            raise bad("returns", f"is not {len(lengths)} finite episode returns")
        learned = arrays.get("episode")
        if learned is not None and learned.shape == (1,) and int(learned[0]) != len(lengths):
            raise bad("lengths", f"lists {len(lengths)} episodes where the agent has learned"
                      f" {int(learned[0])}")


def load_with_fallback(path: str | os.PathLike) -> tuple[dict[str, np.ndarray], dict[str, Any], Path]:
    """:func:`load_arrays` of ``path``, or of the previous good file if ``path`` is damaged."""
    path = Path(path)
    try:
        return (*load_arrays(path), path)
    except CheckpointError as first:
        prev = previous(path)
        if prev.is_file():
            try:
                return (*load_arrays(prev), prev)
            except CheckpointError:
                pass
        raise first from None


# -- whole-agent and per-stage state ------------------------------------------------------------

def clustering_state(stage: ClusteringStage) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    return stage.state_arrays(), {"clustering": dataclasses.asdict(stage.cfg),
                                  "obs_dim": stage.obs_dim, "batch": stage.batch}


def actor_critic_state(stage: ActorCriticStage) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    return stage.state_arrays(), {"actor_critic": dataclasses.asdict(stage.cfg),
                                  "n_actions": stage.n_actions.tolist(),
                                  "rng": stage.rng_states(), "batch": stage.batch}


def agent_state(agent: Agent, index: int | None = None) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Arrays and metadata of the whole agent, or of agent ``index`` of its batch alone (as a
    single agent whose seed is ``seed + index``)."""
    ca, cm = clustering_state(agent.clustering)
    aa, am = actor_critic_state(agent.actor_critic)
    arrays, meta = {**ca, **aa}, {**cm, **am, "kind": "agent"}
    if index is None:
        return arrays, meta
    arrays = {k: v[index:index + 1] for k, v in arrays.items()}
    meta["clustering"] = {**meta["clustering"], "seed": meta["clustering"]["seed"] + index}
    meta["actor_critic"] = {**meta["actor_critic"], "seed": meta["actor_critic"]["seed"] + index}
    meta["rng"] = [meta["rng"][index]]
    meta["batch"] = 1
    return arrays, meta


def save_agent(path: str | os.PathLike, agent: Agent, extra: dict[str, Any] | None = None,
               index: int | None = None) -> Path:
    """Write the whole agent (or agent ``index`` of the batch): weights, thresholds, traces,
    schedules and RNG state."""
    arrays, meta = agent_state(agent, index)
    return save_arrays(path, arrays, {**meta, **(extra or {})})


def restore_clustering(stage: ClusteringStage, arrays: dict[str, np.ndarray], meta: dict[str, Any]
                       ) -> None:
    """Load a clustering state into ``stage``; on any mismatch raise and leave ``stage`` as it was."""
    try:
        stage.load_state_arrays(arrays)
    except (KeyError, ValueError) as exc:
        raise CheckpointError(f"checkpoint does not fit this clustering stage: {exc}") from None


def restore_actor_critic(stage: ActorCriticStage, arrays: dict[str, np.ndarray],
                         meta: dict[str, Any]) -> None:
    """Load an actor-critic state into ``stage``; on mismatch raise and leave ``stage`` untouched."""
    try:
        stage.load_state_arrays(arrays, list(meta["rng"]))
    except (KeyError, TypeError, ValueError, OverflowError) as exc:
        raise CheckpointError(f"checkpoint does not fit this actor-critic: {exc}") from None


def _agent_from_meta(meta: dict[str, Any], batch: int, where: Any) -> Agent:
    """A fresh :class:`Agent` of the shape a checkpoint's metadata describes; forged or broken
    metadata is a :class:`CheckpointError`, never a traceback."""
    from .actor_critic import ActorCriticConfig
    from .agent import Agent
    from .clustering import ClusteringConfig
    from .params import ParamError, build, upgrade_names

    try:
        obs_dim, n_actions = meta["obs_dim"], meta["n_actions"]
        if not isinstance(obs_dim, int) or not 0 < obs_dim <= 100_000 or not isinstance(
                n_actions, list) or not n_actions or not all(
                isinstance(n, int) and 0 < n <= 100_000 for n in n_actions) or len(n_actions) > 64:
            raise CheckpointError(f"{where}: its observation size or action groups are not valid")
        cc = build(ClusteringConfig, upgrade_names(dict(meta["clustering"])))  # older files
        ac = build(ActorCriticConfig, dict(meta["actor_critic"]))
        return Agent(cc, ac, obs_dim, n_actions, batch)
    except CheckpointError:
        raise
    except (KeyError, TypeError, ValueError, OverflowError, ParamError) as exc:
        raise CheckpointError(f"{where}: its settings are not valid ({str(exc)[:200]})") from None


def load_agent(path: str | os.PathLike) -> tuple[Agent, dict[str, Any]]:
    """An :class:`Agent` rebuilt from a checkpoint written by :func:`save_agent`."""
    arrays, meta, _ = load_with_fallback(path)
    if meta.get("kind") != "agent" or not isinstance(meta.get("batch"), int) or \
            not 0 < meta["batch"] <= 100_000:
        raise CheckpointError(f"{path}: not a whole-agent checkpoint")
    agent = _agent_from_meta(meta, meta["batch"], path)
    restore_into(agent, arrays, meta)
    return agent, meta


def load_agents(paths: list[Path]) -> tuple[Agent, list[dict[str, Any]]]:
    """One batched :class:`Agent` from single-agent checkpoints (one per seed), in order."""
    loaded = [load_with_fallback(p)[:2] for p in paths]
    metas = [m for _, m in loaded]
    first = metas[0]
    for p, m in zip(paths, metas, strict=True):
        if m.get("kind") != "agent" or m.get("batch") != 1 or not isinstance(m.get("rng"), list):
            raise CheckpointError(f"{p}: not a single-agent checkpoint")
        if m.get("obs_dim") != first.get("obs_dim") or m.get("n_actions") != first.get("n_actions"):
            raise CheckpointError(f"{p}: another observation or action size than {paths[0]}")
    agent = _agent_from_meta(first, len(paths), paths[0])
    try:
        arrays = {k: np.concatenate([a[k] for a, _ in loaded]) for k in loaded[0][0]}
    except (KeyError, ValueError) as exc:
        raise CheckpointError(f"{paths[0]}: the checkpoints do not fit together ({exc})") from None
    restore_into(agent, arrays, {**first, "rng": [m["rng"][0] for m in metas]})
    return agent, metas


def restore_into(agent: Agent, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
    """Load a whole-agent checkpoint into an existing agent of the same shape."""
    restore_clustering(agent.clustering, arrays, meta)
    restore_actor_critic(agent.actor_critic, arrays, meta)
