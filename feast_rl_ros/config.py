"""Preset files: ROS 2 parameter files that configure the nodes and the command-line tools alike.

A preset is a YAML file in ROS parameter-file form, one section per node::

    env_bridge:
      ros__parameters:
        env_id: CartPole-v1
    clustering:
      ros__parameters:
        eta: 1.0e-3
    actor_critic:
      ros__parameters:
        gamma: 0.95

Each section is validated against the dataclasses that define its parameters (their fields carry
the default, range and description, see :mod:`feast_rl_ros.core.params`).  An unknown section or
key, a wrong type or an out-of-range value raises :class:`PresetError` naming the file and the key.
``--preset`` takes a name in ``config/`` (``cart_pole``) or a path.
"""

from __future__ import annotations

import dataclasses
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from .core.actor_critic import ActorCriticConfig
from .core.clustering import ClusteringConfig
from .core.params import ParamError, build, check_value, param_fields, renamed_hint
from .envs import EnvConfig
from .files import check_regular
from .params_file import ParamsFileError as PresetError  # one error type for files and options
from .params_file import Value, clip, is_wildcard, node_values, parse_value, read_file
from .settings.baselines import PPOConfig, TabularConfig
from .settings.nodes import NODE_SETTINGS

SECTIONS: dict[str, list[type]] = {
    "env_bridge": [EnvConfig, NODE_SETTINGS["env_bridge"]],
    "clustering": [ClusteringConfig, NODE_SETTINGS["clustering"]],
    "actor_critic": [ActorCriticConfig, NODE_SETTINGS["actor_critic"]],
}
"""Node name -> the dataclasses whose fields are that node's parameters: its learning settings
and its node-only settings (feast_rl_ros/settings/nodes.py, no ROS import)."""
NODE_SECTIONS = tuple(SECTIONS)
SECTIONS.update({"tac": [TabularConfig], "ppo": [PPOConfig]})  # baselines' presets (no node)




ROS_BUILTIN_PARAMS = ("use_sim_time", "start_type_description_service", "qos_overrides")
"""Parameters every rclpy node has (or reads): allowed in any section, not ours to check."""


def is_ros_builtin(key: str) -> bool:
    return key in ROS_BUILTIN_PARAMS or key.startswith("qos_overrides.")


def known_keys() -> set[str]:
    """Every parameter of the pipeline's nodes."""
    return {k for name in NODE_SECTIONS for c in SECTIONS[name] for k in param_fields(c)}


@dataclass
class Preset:
    """A validated preset: the settings of each node, plus where they came from."""

    env: EnvConfig
    clustering: ClusteringConfig
    actor_critic: ActorCriticConfig
    extra: dict[str, list[Any]]
    path: Path | None = None

    def with_seed(self, seed: int) -> Preset:
        """The same preset with every node's ``seed`` set to ``seed``."""
        return dataclasses.replace(
            self, env=dataclasses.replace(self.env, seed=seed),
            clustering=dataclasses.replace(self.clustering, seed=seed),
            actor_critic=dataclasses.replace(self.actor_critic, seed=seed))


def config_dirs() -> list[Path]:
    """Where preset names are looked up: ``$FEAST_RL_CONFIG``, the source tree's ``config/``, and
    an installed ``share/feast_rl_ros/config``."""
    dirs = []
    if os.environ.get("FEAST_RL_CONFIG"):
        dirs.append(Path(os.environ["FEAST_RL_CONFIG"]))
    here = Path(__file__).resolve().parent
    dirs.append(here.parent / "config")
    # <prefix>/lib/pythonX.Y/site-packages/feast_rl_ros -> <prefix>/share/feast_rl_ros/config
    prefixes = [Path(sys.prefix)] + ([here.parents[3]] if len(here.parents) > 3 else [])
    dirs.extend(p / "share" / "feast_rl_ros" / "config" for p in prefixes)
    return dirs


def preset_names() -> list[str]:
    names = set()
    for d in config_dirs():
        if d.is_dir():
            names.update(p.stem for p in d.glob("*.yaml") if not p.stem.startswith("tune_"))
    return sorted(names)


def resolve_preset(name_or_path: str | os.PathLike) -> Path:
    """A preset name or a path to the YAML file."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or os.path.lexists(p) or os.sep in str(p):
        check_regular(p, PresetError, "preset file (YAML)")  # says what the path is instead
        return p
    for d in config_dirs():
        cand = d / f"{name_or_path}.yaml"
        if cand.is_file():
            return cand
    raise PresetError(f"unknown preset {str(name_or_path)!r}; known: {preset_names()}")


def section_values(path: Path, namespace: str = "/") -> dict[str, dict[str, Value]]:
    """Each section's (node's) values from a parameter file, under the rules of
    :mod:`feast_rl_ros.params_file` (the nodes' own): a key applies to the node
    ``<namespace>/<name>`` it matches (``/**/clustering``, ``clustering``, ``/**``, ...)."""
    secs = read_file(path)
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    used: set[str] = set()
    out: dict[str, dict[str, Value]] = {}
    for name in SECTIONS:
        values, matched = node_values([path], f"{ns}/{name}", {str(path): secs})
        used.update(m.split(": ", 1)[1] for m in matched)
        known = {k for c in SECTIONS[name] for k in param_fields(c)}
        out[name] = {k: v for k, v in values.items() if not is_ros_builtin(k)
                     and (k in known or not v.wildcard)}
    for key, params in secs.items():
        if key not in used:
            raise PresetError(f"{path}: section '{key}' applies to none of the nodes"
                              f" {sorted(SECTIONS)} (namespace '{namespace}'); use e.g."
                              f" '/**/clustering' for the clustering node in any namespace")
        if is_wildcard(key):
            stray = [k for k in params if not is_ros_builtin(k) and not any(
                k in param_fields(c) for s in SECTIONS.values() for c in s)]
            if stray:
                raise PresetError(f"{path}: unknown key(s) {stray}{renamed_hint(stray)} in section"
                                  f" '{key}'")
    return out


def read_sections(path: Path, namespace: str = "/") -> dict[str, dict[str, Any]]:
    """The values of each node section of a parameter file (``/**`` applies to all)."""
    return {name: {k: v.value for k, v in vals.items()}
            for name, vals in section_values(path, namespace).items()}


def build_section(name: str, values: dict[str, Value | Any], where: str) -> list[Any]:
    """Validate one node's parameters; returns one object per dataclass of the section.  An
    error names the value's source (file and section, ``--set`` or ``-p``)."""
    classes = SECTIONS[name]
    known = {k for c in classes for k in param_fields(c)}
    vals = {k: v if isinstance(v, Value) else Value(v, where) for k, v in values.items()}
    unknown = sorted(set(vals) - known)
    if unknown:
        sources = sorted({vals[k].source for k in unknown})
        raise PresetError(f"{'; '.join(sources)}: unknown key(s) {unknown}{renamed_hint(unknown)}"
                          f" for '{name}'; known keys: {sorted(known)}")
    out = []
    for cls in classes:
        fields = param_fields(cls)
        mine = {}
        for k, v in vals.items():
            if k not in fields:
                continue
            f, info = fields[k]
            try:
                mine[k] = check_value(k, v.value, f, info)
            except ParamError as exc:
                raise PresetError(f"{v.source}: {exc}") from None
        try:
            out.append(build(cls, mine))
        except ParamError as exc:  # a check across keys: name where the keys it names came from
            named = sorted({v.source for k, v in vals.items() if f"'{k}'" in str(exc)}
                           - {where}) or [f"{where}: section '{name}'"]
            raise PresetError(f"{'; '.join(named)}: {exc}") from None
    return out


def load_preset(name_or_path: str | os.PathLike,
                overrides: dict[str, dict[str, Value | Any]] | None = None,
                namespace: str = "/") -> Preset:
    """Read, merge ``overrides`` (``{section: {key: value}}``, plain values or
    :class:`~feast_rl_ros.params_file.Value` with their source, e.g. from ``--set``) and
    validate a preset.  Overrides win over every section of the file."""
    path = resolve_preset(name_or_path)
    sections = section_values(path, namespace)
    for sec, vals in (overrides or {}).items():
        if sec not in SECTIONS:
            raise PresetError(f"override: unknown section '{sec}'; known: {sorted(SECTIONS)}")
        for k, v in vals.items():
            if is_ros_builtin(k):  # rclpy's own (use_sim_time, ...): accepted as in a file
                continue
            sections[sec][k] = v if isinstance(v, Value) else Value(v, f"override {sec}.{k}")
    present = set(SECTIONS) - {"tac", "ppo"} | {n for n in ("tac", "ppo") if sections[n]}
    built = {name: build_section(name, vals, str(path)) for name, vals in sections.items()
             if name in NODE_SECTIONS or name in present}
    return Preset(env=built["env_bridge"][0], clustering=built["clustering"][0],
                  actor_critic=built["actor_critic"][0],
                  extra={k: v[1:] if k in NODE_SECTIONS else v for k, v in built.items()
                         if k not in NODE_SECTIONS or len(v) > 1}, path=path)


def set_overrides(items: list[str] | None, option: str = "--set") -> dict[str, dict[str, Value]]:
    """``SECTION.KEY=VALUE`` items (``feast-rl --set``) as overrides with their source; values
    are read as a ``-p`` value is (YAML, the nodes' rules)."""
    out: dict[str, dict[str, Value]] = {}
    for item in items or []:
        where = f"{option} {clip(item, 60)}"
        head, sep, raw = item.partition("=")
        sec, dot, key = head.partition(".")
        if not sep or not dot or not sec or not key:
            raise PresetError(f"{where}: expected SECTION.KEY=VALUE, e.g. clustering.eta=0.002")
        if sec not in SECTIONS:
            raise PresetError(f"{where}: unknown section '{sec}'; known: {sorted(SECTIONS)}")
        out.setdefault(sec, {})[key] = Value(parse_value(raw, where), where)
    return out


class _FlowListDumper(yaml.SafeDumper):
    """Block mappings, one key a line, with lists in flow style ``[a, b]`` as in config/."""


_FlowListDumper.add_representer(
    list, lambda d, v: d.represent_sequence("tag:yaml.org,2002:seq", v, flow_style=True))


def to_yaml(preset: Preset, header: str = "") -> str:
    """The preset as a ROS parameter file (what ``--params-file`` and ``--preset`` accept)."""
    doc: dict[str, Any] = {}
    objs = {"env_bridge": [preset.env], "clustering": [preset.clustering],
            "actor_critic": [preset.actor_critic]}
    for name, extra in preset.extra.items():
        objs[name] = objs.get(name, []) + list(extra)
    for name, items in objs.items():
        params: dict[str, Any] = {}
        for obj in items:
            params.update(dataclasses.asdict(obj))
        doc[f"/**/{name}"] = {"ros__parameters": params}  # valid under any namespace
    text = yaml.dump(doc, Dumper=_FlowListDumper, sort_keys=False, default_flow_style=False)
    return (header if header.endswith("\n") or not header else header + "\n") + text
