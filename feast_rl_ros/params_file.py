"""The one reader of ROS parameter files, for ``feast-rl`` and the three nodes alike.

A parameter file maps node names to ``ros__parameters``::

    /**:                       # every node
      ros__parameters: {timing: free_running}
    /**/clustering:            # the node named clustering, in any namespace
      ros__parameters: {eta: 1.0e-3}

Section keys follow ROS 2 (rcl): a fully qualified node name (``/agent1/clustering``), a bare
name (``clustering`` = ``/clustering``), or a pattern with ``*`` (one name token) and ``**`` (any
number of tokens).  The rules here are the ones the nodes use too:

* **files**: a regular file only (a directory, FIFO, device or symlink loop is refused before it
  is opened, saying what the path is), at most :data:`MAX_BYTES` bytes, read with that bound;
* **YAML**: ROS's scalars (``1e-3`` is a number, as in rcl), no anchors, aliases or merge keys
  (an alias bomb is refused, not expanded), at most :data:`MAX_DEPTH` levels and
  :data:`MAX_SECTIONS` sections; a key given twice in one mapping, or two sections for the same
  node name (``clustering`` and ``/clustering``), is refused with the file, section and key
  (YAML would keep the last silently, rcl would merge them); a list mixing integers and
  decimals is refused, as rcl refuses it (write ``-1.0``);
* **section keys** are matched token by token (``*`` within a name, ``**`` for any number of
  names) in time proportional to the key's and the name's lengths, never by backtracking;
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
from .files import read_text

MAX_BYTES = 32 * 1024
"""The largest parameter file read: the largest preset has 3 kB, and PyYAML (pure Python) reads
20-100 kB/s on a busy 2-core machine, so a file at the limit is read or refused within 2 s."""
MAX_DEPTH = 16
MAX_SECTIONS = 256
MAX_KEY_LENGTH = 1024
PARAMS_KEY = "ros__parameters"


class ParamsFileError(ParamError):
    """A parameter file (or a ``-p`` / ``--set`` value) that cannot be read."""


def shorten(value: Any, limit: int = 80) -> str:
    """``repr(value)``, cut to ``limit`` characters (error messages never print a whole blob)."""
    return clip(repr(value), limit)


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader with ROS's number rules, no aliases and a depth limit; with
    ``max_top`` set, a top-level mapping of more keys is refused as it is read (not after)."""

    max_top: int | None = None
    _top = 0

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
            if self._depth == 2 and self.max_top is not None:  # a top-level key or its value
                self._top += 1
                if self._top > 2 * self.max_top:
                    raise ParamsFileError(f"more than {self.max_top} sections; a parameter file"
                                          f" may have at most {self.max_top}")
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


def _mapping_keys(node: yaml.MappingNode, path: list[str], sections: bool) -> None:
    """Refuse a key given twice in one mapping (YAML keeps the last one silently) and merge keys
    (``<<``); ``path`` is the keys leading to ``node``, for the message (``sections``: the
    first is a parameter file's section)."""
    seen: dict[str, int] = {}
    for key, _ in node.value:
        line = key.start_mark.line + 1
        if key.tag == "tag:yaml.org,2002:merge":
            raise ParamsFileError(f"YAML merge keys (<<) are not accepted (line {line})")
        if not isinstance(key, yaml.ScalarNode):
            raise ParamsFileError(f"a key must be a name, not a list or mapping (line {line})")
        if key.value in seen:
            name = shorten(key.value)
            if sections and not path:
                place = f"section {name} given twice"
            elif sections and len(path) <= 2:
                place = f"section '{clip(path[0], 80)}': key {name} given twice"
            elif sections:
                place = f"section '{clip(path[0], 80)}': key {shorten('.'.join(path[2:]))}" \
                        f" has {name} twice"
            else:
                place = f"key {name} given twice" + (f" in {shorten('.'.join(path))}" if path
                                                     else "")
            raise ParamsFileError(f"{place} (lines {seen[key.value]} and {line}); YAML would keep"
                                  " the last one silently: give it once")
        seen[key.value] = line


def _check_keys(node: Any, sections: bool, path: list[str] | None = None) -> None:
    """:func:`_mapping_keys` on every mapping of a composed document."""
    path = path or []
    if isinstance(node, yaml.MappingNode):
        _mapping_keys(node, path, sections)
        for key, value in node.value:
            _check_keys(value, sections, [*path, str(key.value)])
    elif isinstance(node, yaml.SequenceNode):
        for item in node.value:
            _check_keys(item, sections, path)


def parse_yaml(text: str, where: str, flat_lists: bool = True, sections: bool = False) -> Any:
    """``text`` as YAML under the rules of the module docstring; ``where`` names it in errors.
    ``flat_lists=False`` for the YAML inside a string parameter (``observation_topics`` is a
    list of mappings), where the other rules still hold; ``sections``: a parameter file (at most
    :data:`MAX_SECTIONS` top-level keys, errors name them as sections)."""
    if len(text.encode()) > MAX_BYTES:
        raise ParamsFileError(f"{where}: {len(text.encode()):,} bytes; a parameter file may have"
                              f" at most {MAX_BYTES:,}")
    loader = _Loader(text)  # a SafeLoader subclass
    loader.max_top = MAX_SECTIONS if sections else None
    try:
        node = loader.get_single_node()
        _check_keys(node, sections)
        data = loader.construct_document(node) if node is not None else None
    except ParamsFileError as exc:
        raise ParamsFileError(f"{where}: {exc}") from None
    except yaml.YAMLError as exc:
        raise ParamsFileError(f"{where}: not valid YAML: {clip(' '.join(str(exc).split()), 200)}"
                              ) from None
    finally:
        loader.dispose()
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


def _tokens(name: str) -> list[str]:
    return [t for t in str(name).strip("/").split("/") if t != ""]


def _token_matches(pattern: str, name: str) -> bool:
    """One name token against a key token in which ``*`` stands for any run of characters: the
    greedy two-pointer match (at most ``len(pattern) * len(name)`` steps, whatever the stars)."""
    p = n = 0
    star, mark = -1, 0
    while n < len(name):
        if p < len(pattern) and pattern[p] == "*":
            star, mark = p, n
            p += 1
        elif p < len(pattern) and pattern[p] == name[n]:
            p += 1
            n += 1
        elif star >= 0:  # let the last star take one more character
            p, mark = star + 1, mark + 1
            n = mark
        else:
            return False
    return pattern[p:].strip("*") == ""


def applies(key: str, fqn: str) -> bool:
    """Whether the section ``key`` of a parameter file applies to the node ``fqn``: ``**`` takes
    any number of name tokens, ``*`` any characters within one.  The names the first ``i`` key
    tokens can reach are kept as a set (no backtracking), so a key of many stars costs no more
    than its length times the name's."""
    names = _tokens(fqn)
    if not str(fqn).startswith("/"):
        return False
    reach = [True] + [False] * len(names)  # reach[j]: the key tokens so far match names[:j]
    for tok in _tokens(key):
        if tok == "**":
            for j in range(1, len(reach)):
                reach[j] = reach[j] or reach[j - 1]
        else:
            reach = [False] + [reach[j] and _token_matches(tok, names[j])
                               for j in range(len(names))]
    return reach[-1] if _tokens(key) else names == []


def is_wildcard(key: str) -> bool:
    """A section for every node (``/**``, ``/ns/*``), not for one node name."""
    tokens = [t for t in str(key).strip("/").split("/") if t]
    return not tokens or "*" in tokens[-1]


def specificity(key: str) -> int:
    """How many name tokens a key spells out: ``/**`` 0, ``/**/clustering`` 1,
    ``/agent1/clustering`` 2.  A more specific section beats a less specific one."""
    return sum(1 for t in str(key).strip("/").split("/") if t and "*" not in t)


def read_file(path: str | Path) -> dict[str, dict[str, Any]]:
    """The sections of a parameter file: ``{key: {name: value}}`` in file order.  Only a regular
    file of at most :data:`MAX_BYTES` is read (:mod:`feast_rl_ros.files`)."""
    path = Path(path)
    text = read_text(path, MAX_BYTES, ParamsFileError, "parameter file (YAML)")
    data = parse_yaml(text, str(path), sections=True)
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ParamsFileError(f"{path}: expected a mapping of node names to '{PARAMS_KEY}'")
    if len(data) > MAX_SECTIONS:
        raise ParamsFileError(f"{path}: {len(data):,} sections; a parameter file may have at most"
                              f" {MAX_SECTIONS}")
    out: dict[str, dict[str, Any]] = {}
    names: dict[str, str] = {}
    for key, body in data.items():
        if len(str(key)) > MAX_KEY_LENGTH:
            raise ParamsFileError(f"{path}: section key {shorten(key)} has {len(str(key)):,}"
                                  f" characters; at most {MAX_KEY_LENGTH}")
        same = names.setdefault("/" + "/".join(_tokens(key)), str(key))
        if same != str(key):
            raise ParamsFileError(f"{path}: sections '{clip(same, 80)}' and '{clip(str(key), 80)}'"
                                  " are for the same node name; give its keys in one section")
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
