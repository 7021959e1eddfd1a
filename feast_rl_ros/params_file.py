"""The one reader of ROS parameter files, for ``feast-rl`` and the three nodes alike.

A parameter file maps node names to ``ros__parameters``::

    /**:                       # every node
      ros__parameters: {timing: free_running}
    /**/clustering:            # the node named clustering, in any namespace
      ros__parameters: {eta: 1.0e-3}

Section keys follow ROS 2 (rcl): a fully qualified node name (``/agent1/clustering``), a bare
name (``clustering`` = ``/clustering``), or a pattern with ``*`` (one name token) and ``**`` (any
number of tokens).  The rules here are the ones the nodes use too:

* **YAML**: ROS's scalars (``1e-3`` is a number, as in rcl), no anchors or aliases (an alias
  bomb is refused, not expanded), at most :data:`MAX_BYTES` bytes and :data:`MAX_DEPTH` levels;
  a list mixing integers and decimals is refused, as rcl refuses it (write ``-1.0``);
* **precedence**, lowest first: files in the order given; within a file, the less specific
  sections before the more specific (``/**``, then ``/**/clustering``, then
  ``/agent1/clustering``); then ``-p name:=value`` on the command line (and ``--set`` /
  ``--seed`` of ``feast-rl``), whatever the order of the sections.

Each value keeps where it came from (:class:`Value`), so an error names the file and section,
the ``-p`` argument or the ``--set`` option that gave it.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from .core.params import ParamError, clip

MAX_BYTES = 1_000_000
MAX_DEPTH = 16
PARAMS_KEY = "ros__parameters"


class ParamsFileError(ParamError):
    """A parameter file (or a ``-p`` / ``--set`` value) that cannot be read."""


def shorten(value: Any, limit: int = 80) -> str:
    """``repr(value)``, cut to ``limit`` characters (error messages never print a whole blob)."""
    return clip(repr(value), limit)


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader with ROS's number rules, no aliases and a depth limit."""

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise ParamsFileError(f"YAML aliases (*{event.anchor}) are not accepted in parameter"
                                  f" files (line {event.start_mark.line + 1})")
        self._depth = getattr(self, "_depth", 0) + 1
        try:
            if self._depth > MAX_DEPTH:
                mark = self.peek_event().start_mark
                raise ParamsFileError(f"nested deeper than {MAX_DEPTH} levels (line {mark.line + 1})")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


# rcl reads "1e-3" as a double (strtod); YAML 1.1 would read it as a string
_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"))


def _check_lists(data: Any, where: str, path: str = "") -> None:
    if isinstance(data, dict):
        for k, v in data.items():
            _check_lists(v, where, f"{path}.{k}" if path else str(k))
    elif isinstance(data, list):
        kinds = {type(v) for v in data}
        if {int, float} <= kinds and bool not in kinds:
            raise ParamsFileError(f"{where}: '{path}' mixes integers and decimals"
                                  f" ({shorten(data)}); ROS refuses such a list: write every"
                                  " number with a decimal point, e.g. -1.0")
        for v in data:
            if isinstance(v, (dict, list)):
                raise ParamsFileError(f"{where}: '{path}' holds a nested list or mapping; parameter"
                                      " arrays are flat")


def parse_yaml(text: str, where: str, flat_lists: bool = True) -> Any:
    """``text`` as YAML under the rules of the module docstring; ``where`` names it in errors.
    ``flat_lists=False`` for the YAML inside a string parameter (``observation_topics`` is a
    list of mappings), where the other rules still hold."""
    if len(text.encode()) > MAX_BYTES:
        raise ParamsFileError(f"{where}: {len(text.encode()):,} bytes; a parameter file may have"
                              f" at most {MAX_BYTES:,}")
    try:
        data = yaml.load(text, Loader=_Loader)  # a SafeLoader subclass
    except ParamsFileError as exc:
        raise ParamsFileError(f"{where}: {exc}") from None
    except yaml.YAMLError as exc:
        raise ParamsFileError(f"{where}: not valid YAML: {clip(' '.join(str(exc).split()), 200)}"
                              ) from None
    if flat_lists:
        _check_lists(data, where)
    return data


def parse_value(text: str, where: str) -> Any:
    """One value as rcl reads a ``-p name:=value`` (YAML, the same rules)."""
    value = parse_yaml(text, where)
    if isinstance(value, dict):
        raise ParamsFileError(f"{where}: a parameter value cannot be a mapping")
    return value


@dataclass(frozen=True)
class Value:
    """A parameter value and where it came from (``file.yaml, section /**/clustering``,
    ``-p eta:=0.1``, ``--set clustering.eta=0.1``); ``wildcard``: from a section for every node
    (``/**``)."""

    value: Any
    source: str
    wildcard: bool = False


def key_pattern(key: str) -> re.Pattern[str]:
    """The regular expression of the fully qualified node names a section key applies to."""
    tokens = [t for t in str(key).strip("/").split("/") if t != ""]
    out = ""
    for t in tokens:
        if t == "**":
            out += "(?:/[^/]+)*"
        else:
            out += "/" + "[^/]*".join(re.escape(p) for p in t.split("*"))
    return re.compile(out or "/")


def applies(key: str, fqn: str) -> bool:
    """Whether the section ``key`` of a parameter file applies to the node ``fqn``."""
    return key_pattern(key).fullmatch(fqn) is not None


def is_wildcard(key: str) -> bool:
    """A section for every node (``/**``, ``/ns/*``), not for one node name."""
    tokens = [t for t in str(key).strip("/").split("/") if t]
    return not tokens or "*" in tokens[-1]


def specificity(key: str) -> int:
    """How many name tokens a key spells out: ``/**`` 0, ``/**/clustering`` 1,
    ``/agent1/clustering`` 2.  A more specific section beats a less specific one."""
    return sum(1 for t in str(key).strip("/").split("/") if t and "*" not in t)


def read_file(path: str | Path) -> dict[str, dict[str, Any]]:
    """The sections of a parameter file: ``{key: {name: value}}`` in file order."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ParamsFileError(f"{path}: cannot read it ({exc.strerror})") from None
    if len(raw) > MAX_BYTES:
        raise ParamsFileError(f"{path}: {len(raw):,} bytes; a parameter file may have at most"
                              f" {MAX_BYTES:,}")
    try:
        text = raw.decode()
    except UnicodeDecodeError:
        raise ParamsFileError(f"{path}: not UTF-8 text") from None
    data = parse_yaml(text, str(path))
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ParamsFileError(f"{path}: expected a mapping of node names to '{PARAMS_KEY}'")
    out: dict[str, dict[str, Any]] = {}
    for key, body in data.items():
        if not isinstance(body, dict) or set(body) != {PARAMS_KEY}:
            raise ParamsFileError(f"{path}: section '{key}' must contain exactly '{PARAMS_KEY}'")
        params = body[PARAMS_KEY] or {}
        if not isinstance(params, dict):
            raise ParamsFileError(f"{path}: '{key}.{PARAMS_KEY}' must be a mapping")
        out[str(key)] = {str(k): v for k, v in params.items()}
    return out


def node_values(files: Iterable[str | Path], fqn: str,
                sections: dict[str, dict[str, dict[str, Any]]] | None = None
                ) -> tuple[dict[str, Value], list[str]]:
    """The values the parameter ``files`` give the node ``fqn``, by the precedence of the module
    docstring, and the keys of the sections that applied (empty: no section is for this node)."""
    values: dict[str, Value] = {}
    matched: list[str] = []
    for f in files:
        secs = sections[str(f)] if sections is not None else read_file(f)
        ordered = sorted(secs.items(), key=lambda kv: specificity(kv[0]))  # least specific first
        for key, params in ordered:
            if not applies(key, fqn):
                continue
            matched.append(f"{f}: {key}")
            for name, v in params.items():
                values[name] = Value(v, f"{f}, section '{key}'", is_wildcard(key))
    return values, matched


def ros_args(argv: list[str]) -> tuple[list[str], dict[str, Value]]:
    """The ``--params-file`` paths and the ``-p name:=value`` overrides of a command line's ROS
    arguments (the parts after ``--ros-args``, up to ``--``)."""
    files: list[str] = []
    overrides: dict[str, Value] = {}
    inside = False
    it = iter(argv)
    for a in it:
        if a == "--ros-args":
            inside = True
            continue
        if a == "--":
            inside = False
            continue
        if not inside:
            continue
        if a == "--params-file":
            files.append(next(it, ""))
        elif a in ("-p", "--param"):
            item = next(it, "")
            name, sep, text = item.partition(":=")
            if not sep:
                raise ParamsFileError(f"-p {item}: expected name:=value")
            where = f"-p {clip(item, 60)}"
            overrides[name] = Value(parse_value(text, where), where)
    return files, overrides
