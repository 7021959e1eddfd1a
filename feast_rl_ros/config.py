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
from .core.params import ParamError, build, param_fields
from .envs import EnvConfig
from .experiments.baselines.ppo import PPOConfig
from .experiments.baselines.tac import TabularConfig
from .nodes.settings import NODE_SETTINGS

SECTIONS: dict[str, list[type]] = {
    "env_bridge": [EnvConfig, NODE_SETTINGS["env_bridge"]],
    "clustering": [ClusteringConfig, NODE_SETTINGS["clustering"]],
    "actor_critic": [ActorCriticConfig, NODE_SETTINGS["actor_critic"]],
}
"""Node name -> the dataclasses whose fields are that node's parameters: its learning settings
and its node-only settings (feast_rl_ros/nodes/settings.py, no ROS import)."""
NODE_SECTIONS = tuple(SECTIONS)
SECTIONS.update({"tac": [TabularConfig], "ppo": [PPOConfig]})  # baselines' presets (no node)


class PresetError(ParamError):
    """A preset file that cannot be used; the message names the file and the key."""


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
    if p.suffix in (".yaml", ".yml") or p.exists():
        if not p.is_file():
            raise PresetError(f"{p}: no such preset file")
        return p
    for d in config_dirs():
        cand = d / f"{name_or_path}.yaml"
        if cand.is_file():
            return cand
    raise PresetError(f"unknown preset {str(name_or_path)!r}; known: {preset_names()}")


def read_sections(path: Path) -> dict[str, dict[str, Any]]:
    """The ``ros__parameters`` of each node section of a parameter file (``/**`` applies to all)."""
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise PresetError(f"{path}: not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise PresetError(f"{path}: expected a mapping of node names to 'ros__parameters'")
    common: dict[str, Any] = {}
    out: dict[str, dict[str, Any]] = {}
    for node, body in data.items():
        name = str(node).lstrip("/")
        if not isinstance(body, dict) or set(body) != {"ros__parameters"}:
            raise PresetError(f"{path}: section '{node}' must contain exactly 'ros__parameters'")
        params = body["ros__parameters"] or {}
        if not isinstance(params, dict):
            raise PresetError(f"{path}: '{node}.ros__parameters' must be a mapping")
        if name == "**":
            common.update(params)
            continue
        if name not in SECTIONS:
            raise PresetError(f"{path}: unknown node section '{node}'; known: {sorted(SECTIONS)}")
        out[name] = dict(params)
    for name in SECTIONS:
        merged = {k: v for k, v in common.items() if any(k in param_fields(c) for c in SECTIONS[name])}
        merged.update(out.get(name, {}))
        out[name] = {k: v for k, v in merged.items() if not is_ros_builtin(k)}
    stray = [k for k in common if not is_ros_builtin(k)
             and not any(k in param_fields(c) for s in SECTIONS.values() for c in s)]
    if stray:
        raise PresetError(f"{path}: unknown key(s) {stray} in section '/**'")
    return out


def build_section(name: str, values: dict[str, Any], where: str) -> list[Any]:
    """Validate one node's parameters; returns one object per dataclass of the section."""
    classes = SECTIONS[name]
    known = {k for c in classes for k in param_fields(c)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise PresetError(f"{where}: unknown key(s) {unknown} in section '{name}'; known keys:"
                          f" {sorted(known)}")
    out = []
    for cls in classes:
        mine = {k: v for k, v in values.items() if k in param_fields(cls)}
        try:
            out.append(build(cls, mine))
        except ParamError as exc:
            raise PresetError(f"{where}: section '{name}': {exc}") from None
    return out


def load_preset(name_or_path: str | os.PathLike, overrides: dict[str, dict[str, Any]] | None = None
                ) -> Preset:
    """Read, merge ``overrides`` (``{section: {key: value}}``) and validate a preset."""
    path = resolve_preset(name_or_path)
    sections = read_sections(path)
    for sec, vals in (overrides or {}).items():
        if sec not in SECTIONS:
            raise PresetError(f"override: unknown section '{sec}'")
        sections[sec].update(vals)
    present = {str(k).lstrip("/") for k in yaml.safe_load(path.read_text())} | set(overrides or {})
    built = {name: build_section(name, vals, str(path)) for name, vals in sections.items()
             if name in NODE_SECTIONS or name in present}
    return Preset(env=built["env_bridge"][0], clustering=built["clustering"][0],
                  actor_critic=built["actor_critic"][0],
                  extra={k: v[1:] if k in NODE_SECTIONS else v for k, v in built.items()
                         if k not in NODE_SECTIONS or len(v) > 1}, path=path)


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
        doc[name] = {"ros__parameters": params}
    text = yaml.dump(doc, Dumper=_FlowListDumper, sort_keys=False, default_flow_style=False)
    return (header if header.endswith("\n") or not header else header + "\n") + text
