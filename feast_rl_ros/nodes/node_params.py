"""A node's parameters from dataclasses: declared with descriptors, read with feast-rl's rules,
changed live with the field's own checks.

Every :func:`~feast_rl_ros.core.params.param` field of a node's dataclasses is a declared ROS
parameter whose descriptor carries the field's description and range; structural fields
(``live=False``) are read-only.  The values a node starts with are read from its command line by
:mod:`feast_rl_ros.params_file` (the reader ``feast-rl`` uses, with its precedence).  A live change
is checked by :func:`~feast_rl_ros.core.params.check_value` and the dataclass's ``validate()`` and
refused with the reason (cut to :data:`REASON_LIMIT` characters); an integer where a decimal is
expected is taken, as in a file, and a value of another type is refused with the type names.
An accepted value is in effect at once (:meth:`NodeParameters.settings_changed`).
"""

from __future__ import annotations

import array
import dataclasses
import sys
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.parameter import Parameter

from ..core.params import ParamError, check_value, clip, field_default, param_fields, renamed_hint
from ..params_file import Value, node_values, read_file
from ..params_file import ros_args as ros_args_of

REASON_LIMIT = 300
"""Characters of a refused parameter's reason (a 10^6-element list is not echoed back whole)."""

_T = Parameter.Type
_TYPE_NAMES = {_T.DOUBLE: "a decimal number (double)", _T.INTEGER: "an integer", _T.BOOL: "a bool",
               _T.STRING: "a string", _T.DOUBLE_ARRAY: "a list of decimals",
               _T.INTEGER_ARRAY: "a list of integers", _T.STRING_ARRAY: "a list of strings",
               _T.BOOL_ARRAY: "a list of bools", _T.BYTE_ARRAY: "a list of bytes"}


def _descriptor(name: str, f: dataclasses.Field, info: Any) -> ParameterDescriptor:
    doc = info.doc
    if info.choices:
        doc += f" (one of: {', '.join(info.choices)})"
    if not info.live:
        doc += " [read-only while running: restart the node to change it]"
    d = ParameterDescriptor(name=name, description=doc, read_only=not info.live)
    default = field_default(f)
    if isinstance(default, (bool, list, str)):
        if isinstance(default, list) and (info.low is not None or info.high is not None):
            d.additional_constraints = f"every element in [{info.low}, {info.high}]"
        return d
    if isinstance(default, int) and (info.low is not None or info.high is not None):
        d.integer_range = [IntegerRange(from_value=int(info.low if info.low is not None else -2**63),
                                        to_value=int(info.high if info.high is not None else 2**63 - 1),
                                        step=0)]
    elif isinstance(default, float) and (info.low is not None or info.high is not None):
        d.floating_point_range = [FloatingPointRange(
            from_value=float(info.low if info.low is not None else -sys.float_info.max),
            to_value=float(info.high if info.high is not None else sys.float_info.max), step=0.0)]
    return d


def _typed_parameter(name: str, value: Any, default: Any) -> Parameter:
    """``value`` (already checked) as a Parameter of the type the field is declared with."""
    if isinstance(value, list):
        ints = bool(default) and all(isinstance(d, int) and not isinstance(d, bool) for d in default)
        kind = Parameter.Type.INTEGER_ARRAY if ints else Parameter.Type.DOUBLE_ARRAY
        return Parameter(name, kind, [int(x) for x in value] if ints else [float(x) for x in value])
    return Parameter(name, value=value)


def _ros_value(v: Any) -> Any:
    if isinstance(v, (array.array, tuple)):
        return list(v)
    if hasattr(v, "tolist"):
        return v.tolist()
    return v


class NodeParameters:
    """Mixin of :class:`rclpy.node.Node` (it comes first in the bases): ``self.<attr>`` is a
    settings dataclass for each :meth:`declare_config`; an accepted live change replaces it at
    once and calls :meth:`settings_changed`.  The node sets ``_given`` (its command line's values,
    :meth:`_values_from`) and ``_owners`` before declaring."""

    def _values_from(self, ros_args: list[str] | None, explicit: list[Parameter]
                     ) -> dict[str, Value]:
        """This node's parameter values from its command line (``--params-file``, ``-p``), read
        by :mod:`feast_rl_ros.params_file` with ``feast-rl``'s rules and precedence: ``-p`` wins
        over every section of every file, whatever their order (rcl alone lets a node-specific
        section beat ``-p`` when a ``/**`` section comes first).  Values given to the
        constructor (``parameter_overrides``, the tests') win over both."""
        if not ros_args:
            return {}
        files, cli = ros_args_of(ros_args)
        fqn = self.get_fully_qualified_name()
        values, matched = node_values(files, fqn)
        if files and not matched:
            keys = sorted({k for f in files for k in read_file(f)})
            raise ParamError(f"no section of {', '.join(files)} applies to {fqn} (sections: {keys});"
                             f" write '/**/{self.get_name()}:' to reach this node in any namespace")
        values.update(cli)
        given = {p.name for p in explicit}
        return {k: v for k, v in values.items() if k not in given}

    def declare_config(self, attr: str, cls: type) -> Any:
        values: dict[str, Any] = {}
        for name, (f, info) in param_fields(cls).items():
            default = field_default(f)
            desc = _descriptor(name, f, info)
            v = self._given.get(name)
            if v is not None:  # checked by feast-rl's rules, typed as declared, from its source
                if name == "checkpoint_path" and v.wildcard and v.value:
                    raise ParamError(f"{v.source}: 'checkpoint_path' in a wildcard section would"
                                     " make every node write the same file; set it per node")
                try:
                    checked = check_value(name, v.value, f, info)
                except ParamError as exc:
                    raise ParamError(f"{v.source}: {exc}") from None
                self._parameter_overrides[name] = _typed_parameter(name, checked, default)
            try:
                if isinstance(default, list) and not default:
                    p = self.declare_parameter(name, Parameter.Type.DOUBLE_ARRAY, desc)
                else:
                    p = self.declare_parameter(name, default, desc)
            except Exception as exc:  # wrong type in a params file, out-of-range value
                raise ParamError(f"parameter '{name}' of {self.get_name()}: {exc}"
                                 f" (expected a value like {default!r})") from None
            if p.value is not None:
                values[name] = _ros_value(p.value)
            self._owners[name] = (attr, cls)
        from ..core.params import build

        obj = build(cls, values, where=f"{self.get_name()} parameters")
        setattr(self, attr, obj)
        return obj

    def start_params(self) -> None:
        """Refuse overrides (``--params-file``, ``-p``) that name no parameter of the pipeline
        (a typo would otherwise be ignored by rclpy), then accept live changes."""
        from ..config import is_ros_builtin, known_keys

        known = known_keys()
        unknown = sorted(n for n in self._parameter_overrides
                         if not self.has_parameter(n) and not is_ros_builtin(n) and n not in known)
        if unknown:
            where = sorted({self._given[n].source for n in unknown if n in self._given}) or \
                ["--params-file or -p"]
            raise ParamError(f"unknown parameter(s) {unknown}{renamed_hint(unknown)} for node"
                             f" {self.get_name()} (from"
                             f" {'; '.join(where)}); its parameters: {sorted(self._owners)}")
        self.add_on_set_parameters_callback(self._on_set)

    def _coerce(self, params: list[Parameter]) -> list[Parameter] | SetParametersResult:
        """What a file accepts, a live change accepts: an integer (or integer list) for a decimal
        parameter is taken as a decimal; a value of another type is refused with the type names
        (rclpy's own reason gives numeric type codes)."""
        out = []
        for p in params:
            owner = self._owners.get(p.name)
            if owner is None or not self.has_parameter(p.name):
                out.append(p)
                continue
            want = self.get_parameter(p.name).type_
            T = Parameter.Type
            if want == T.DOUBLE and p.type_ == T.INTEGER:
                p = Parameter(p.name, T.DOUBLE, float(p.value))
            elif want == T.DOUBLE_ARRAY and p.type_ == T.INTEGER_ARRAY:
                p = Parameter(p.name, T.DOUBLE_ARRAY, [float(x) for x in p.value])
            elif want == T.INTEGER_ARRAY and p.type_ == T.DOUBLE_ARRAY and not len(p.value):
                p = Parameter(p.name, T.INTEGER_ARRAY, [])
            elif p.type_ != want and p.type_ != T.NOT_SET:
                return SetParametersResult(successful=False, reason=clip(
                    f"'{p.name}' is {_TYPE_NAMES.get(want, want.name)}; got"
                    f" {_TYPE_NAMES.get(p.type_, p.type_.name)} {clip(repr(_ros_value(p.value)), 60)}",
                    REASON_LIMIT))
            out.append(p)
        return out

    def set_parameters_atomically(self, parameter_list: list[Parameter]) -> SetParametersResult:
        """As Node's (the parameter service's path), with :meth:`_coerce` first and the reason
        cut to :data:`REASON_LIMIT` characters."""
        checked = self._coerce(parameter_list)
        if isinstance(checked, SetParametersResult):
            return checked
        result = super().set_parameters_atomically(checked)
        result.reason = clip(result.reason, REASON_LIMIT)
        return result

    def set_parameters(self, parameter_list: list[Parameter]) -> list[SetParametersResult]:
        return [self.set_parameters_atomically([p]) for p in parameter_list]

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        changes: dict[str, dict[str, Any]] = {}
        for p in params:
            owner = self._owners.get(p.name)
            if owner is None:
                continue
            attr, cls = owner
            f, info = param_fields(cls)[p.name]
            try:
                changes.setdefault(attr, {})[p.name] = check_value(p.name, _ros_value(p.value), f, info)
            except ParamError as exc:
                return SetParametersResult(successful=False, reason=clip(str(exc), REASON_LIMIT))
        new: dict[str, Any] = {}
        for attr, ch in changes.items():
            obj = dataclasses.replace(getattr(self, attr), **ch)
            try:
                validate = getattr(obj, "validate", None)
                if validate is not None:
                    validate()
                self.check_change(attr, obj)
            except (ParamError, ValueError) as exc:
                return SetParametersResult(successful=False, reason=clip(str(exc), REASON_LIMIT))
            new[attr] = obj
        for attr, obj in new.items():  # in effect at once: the next message is handled with it
            setattr(self, attr, obj)
        if new and getattr(self, "configured", True):  # unconfigured: configure takes them
            self.settings_changed(set(new))
        for ch in changes.values():
            self.get_logger().info(f"parameters {clip(str(ch), 200)} accepted and in effect")
        return SetParametersResult(successful=True)

    def check_change(self, attr: str, obj: Any) -> None:
        """Subclasses: raise ``ParamError`` to refuse a new settings object."""

    def settings_changed(self, attrs: set[str]) -> None:
        """Subclasses: settings objects ``attrs`` were just replaced (hand them to the stage)."""
