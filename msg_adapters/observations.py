"""Observation adapters: a ROS message -> a 1-D float64 numpy array.

Every adapter is a class configured once with keyword options (checked at construction, so a bad
configuration fails at start-up) and then called on each message::

    obs = JointStateObservation(joints=["shoulder", "elbow"], fields=["position", "velocity"])
    obs(msg)          # -> array([q_shoulder, q_elbow, dq_shoulder, dq_elbow])
    obs.names         # -> ['shoulder.position', 'elbow.position', 'shoulder.velocity', ...]
    obs.msg_type()    # -> sensor_msgs.msg.JointState (imported on first use)

Common options (all adapters): ``nonfinite`` = ``"raise"`` (default: NaN/inf -> AdapterError),
``"keep"`` or ``"zero"``; ``low`` / ``high`` = optional bounds (a number or one per element) and
``out_of_range`` = ``"raise"`` (default) or ``"clip"``.  Messages are read by attribute, so any
object with the right fields works (handy in tests); nothing here imports rclpy.

:func:`concatenate` joins several topics' arrays in a configured order, and
:class:`ObservationAssembler` keeps the latest array per topic for a node's callbacks.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np

from msg_adapters._util import (
    NONFINITE_POLICIES,
    OUT_OF_RANGE_POLICIES,
    apply_bounds,
    apply_nonfinite,
    as_bounds,
    check_choice,
    get_attr_path,
    import_message,
    quaternion_to_rpy,
)
from msg_adapters.errors import AdapterError
from msg_adapters.registry import register_observation

__all__ = [
    "Float32MultiArrayObservation",
    "Float64MultiArrayObservation",
    "ImuObservation",
    "JointStateObservation",
    "ObservationAdapter",
    "ObservationAssembler",
    "OdometryObservation",
    "TwistObservation",
    "concatenate",
]


class ObservationAdapter:
    """Base class: subclasses implement :meth:`extract` and set ``type_name``."""

    type_name: ClassVar[str] = ""
    adapter_name: ClassVar[str] = ""

    def __init__(
        self,
        *,
        nonfinite: str = "raise",
        low: float | Sequence[float] | None = None,
        high: float | Sequence[float] | None = None,
        out_of_range: str = "raise",
    ) -> None:
        self.nonfinite = check_choice("nonfinite", nonfinite, NONFINITE_POLICIES)
        self.out_of_range = check_choice("out_of_range", out_of_range, OUT_OF_RANGE_POLICIES)
        self.low = as_bounds(low, self.size, "low")
        self.high = as_bounds(high, self.size, "high")
        if self.low is not None and self.high is not None:
            lo, hi = np.broadcast_arrays(self.low, self.high)
            if (lo > hi).any():
                raise AdapterError(f"option low {self.low.tolist()} exceeds high {self.high.tolist()}")

    # -- to override -------------------------------------------------------------------------
    @property
    def size(self) -> int | None:
        """Length of the arrays produced, when fixed by the options (else None)."""
        return None

    @property
    def names(self) -> list[str] | None:
        """A label per element, when fixed by the options (else None)."""
        return None

    def extract(self, msg: Any) -> np.ndarray:
        raise NotImplementedError

    # -- public --------------------------------------------------------------------------------
    def msg_type(self) -> type:
        """The ROS message class this adapter reads (imports the message package)."""
        return import_message(self.type_name)

    def __call__(self, msg: Any) -> np.ndarray:
        values = np.asarray(self.extract(msg), dtype=np.float64).reshape(-1)
        if self.size is not None and values.size != self.size:
            raise AdapterError(f"{self.type_name}: expected {self.size} values, got {values.size}")
        names = self.names
        values = apply_nonfinite(values, self.nonfinite, names, self.type_name)
        return apply_bounds(values, self.low, self.high, self.out_of_range, names, self.type_name)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(size={self.size})"


# ------------------------------------------------------------------------------ multi arrays
class _MultiArrayObservation(ObservationAdapter):
    """``data[layout.data_offset:]``, optionally a selection of indices, optionally a fixed length."""

    def __init__(
        self,
        *,
        expected_length: int | None = None,
        indices: Sequence[int] | None = None,
        **common: Any,
    ) -> None:
        if expected_length is not None and (
            isinstance(expected_length, bool) or not isinstance(expected_length, int) or expected_length < 1
        ):
            raise AdapterError(f"option expected_length must be a positive int, got {expected_length!r}")
        self.expected_length = expected_length
        if indices is not None:
            idx = list(indices)
            if not idx or not all(isinstance(i, int) and not isinstance(i, bool) for i in idx):
                raise AdapterError(f"option indices must be a non-empty list of ints, got {indices!r}")
            if expected_length is not None:
                bad = [i for i in idx if not -expected_length <= i < expected_length]
                if bad:
                    raise AdapterError(
                        f"option indices {bad} out of range for expected_length={expected_length}"
                    )
            self.indices: list[int] | None = idx
        else:
            self.indices = None
        super().__init__(**common)

    @property
    def size(self) -> int | None:
        return len(self.indices) if self.indices is not None else self.expected_length

    @property
    def names(self) -> list[str] | None:
        if self.indices is not None:
            return [f"data[{i}]" for i in self.indices]
        if self.expected_length is not None:
            return [f"data[{i}]" for i in range(self.expected_length)]
        return None

    def extract(self, msg: Any) -> np.ndarray:
        data = np.asarray(get_attr_path(msg, "data", self.type_name), dtype=np.float64).reshape(-1)
        layout = getattr(msg, "layout", None)
        offset = int(getattr(layout, "data_offset", 0) or 0)
        if offset:
            if offset > data.size:
                raise AdapterError(
                    f"{self.type_name}: layout.data_offset={offset} beyond data length {data.size}"
                )
            data = data[offset:]
        if self.expected_length is not None and data.size != self.expected_length:
            raise AdapterError(
                f"{self.type_name}: expected {self.expected_length} values, got {data.size}"
                + (f" (after data_offset={offset})" if offset else "")
            )
        if self.indices is not None:
            bad = [i for i in self.indices if not -data.size <= i < data.size]
            if bad:
                raise AdapterError(f"{self.type_name}: indices {bad} out of range for {data.size} values")
            data = data[self.indices]
        return data


@register_observation("float32_multi_array")
class Float32MultiArrayObservation(_MultiArrayObservation):
    """std_msgs/msg/Float32MultiArray -> its data (float64)."""

    type_name = "std_msgs/msg/Float32MultiArray"


@register_observation("float64_multi_array")
class Float64MultiArrayObservation(_MultiArrayObservation):
    """std_msgs/msg/Float64MultiArray -> its data."""

    type_name = "std_msgs/msg/Float64MultiArray"


# ------------------------------------------------------------------------------ JointState
JOINT_FIELDS = ("position", "velocity", "effort")


@register_observation("joint_state")
class JointStateObservation(ObservationAdapter):
    """sensor_msgs/msg/JointState -> the chosen fields of the chosen joints, by name.

    ``joints``: joint names in the wanted order (required).  ``fields``: any of position,
    velocity, effort, in the wanted order.  ``layout``: ``"by_field"`` (default:
    all positions, then all velocities, ...) or ``"by_joint"`` (j1.position, j1.velocity, j2...).
    The message may list more joints, in any order; a configured joint missing from it, or a
    requested field with fewer entries than names (e.g. an empty ``velocity``), is an AdapterError.
    """

    type_name = "sensor_msgs/msg/JointState"

    def __init__(
        self,
        *,
        joints: Sequence[str],
        fields: Sequence[str] = ("position",),
        layout: str = "by_field",
        **common: Any,
    ) -> None:
        if isinstance(joints, str) or not joints or not all(isinstance(j, str) and j for j in joints):
            raise AdapterError(f"option joints must be a non-empty list of joint names, got {joints!r}")
        if len(set(joints)) != len(joints):
            raise AdapterError(f"option joints has duplicates: {list(joints)}")
        fields = [fields] if isinstance(fields, str) else list(fields)
        bad = [f for f in fields if f not in JOINT_FIELDS]
        if not fields or bad or len(set(fields)) != len(fields):
            raise AdapterError(
                f"option fields must be distinct entries of {list(JOINT_FIELDS)}, got {fields!r}"
            )
        self.joints = list(joints)
        self.fields = fields
        self.layout = check_choice("layout", layout, ("by_field", "by_joint"))
        self._cache_key: tuple[str, ...] | None = None
        self._cache_idx: list[int] = []
        super().__init__(**common)

    @property
    def size(self) -> int:
        return len(self.joints) * len(self.fields)

    @property
    def names(self) -> list[str]:
        if self.layout == "by_field":
            return [f"{j}.{f}" for f in self.fields for j in self.joints]
        return [f"{j}.{f}" for j in self.joints for f in self.fields]

    def _indices(self, names: Sequence[str]) -> list[int]:
        key = tuple(names)
        if key != self._cache_key:
            where = {}
            for i, n in enumerate(key):
                where.setdefault(n, i)
            missing = [j for j in self.joints if j not in where]
            if missing:
                raise AdapterError(
                    f"{self.type_name}: joint(s) {missing} not in message (it has {list(key)})"
                )
            self._cache_key, self._cache_idx = key, [where[j] for j in self.joints]
        return self._cache_idx

    def extract(self, msg: Any) -> np.ndarray:
        names = list(get_attr_path(msg, "name", self.type_name))
        idx = self._indices(names)
        cols = []
        for f in self.fields:
            arr = np.asarray(get_attr_path(msg, f, self.type_name), dtype=np.float64).reshape(-1)
            if arr.size < len(names):
                short = [self.joints[k] for k, i in enumerate(idx) if i >= arr.size]
                if short:
                    raise AdapterError(
                        f"{self.type_name}: field {f!r} has {arr.size} entries for {len(names)} names; "
                        f"no {f} for joint(s) {short}"
                    )
            cols.append(arr[idx])
        stacked = np.stack(cols)  # (fields, joints)
        return stacked.reshape(-1) if self.layout == "by_field" else stacked.T.reshape(-1)


# ------------------------------------------------------------------------------ field tables
def _expand(
    fields: Sequence[str] | str, groups: Mapping[str, tuple[str, ...]], valid: Sequence[str], what: str
) -> list[str]:
    fields = [fields] if isinstance(fields, str) else list(fields)
    out: list[str] = []
    for f in fields:
        out.extend(groups.get(f, (f,)))
    bad = [f for f in out if f not in valid]
    if not out or bad:
        raise AdapterError(
            f"{what}: unknown field(s) {bad or fields}; valid fields: {list(valid)}; groups: {sorted(groups)}"
        )
    if len(set(out)) != len(out):
        raise AdapterError(f"{what}: fields repeat after expanding groups: {out}")
    return out


_XYZ = ("x", "y", "z")
_RPY = ("roll", "pitch", "yaw")
_QUAT = ("qx", "qy", "qz", "qw")
_QUAT_ATTR = {"qx": "x", "qy": "y", "qz": "z", "qw": "w"}


class _FieldObservation(ObservationAdapter):
    """Adapters whose output is a configured list of named scalar fields."""

    VALID: ClassVar[tuple[str, ...]] = ()
    GROUPS: ClassVar[dict[str, tuple[str, ...]]] = {}
    DEFAULT: ClassVar[tuple[str, ...]] = ()

    def __init__(self, *, fields: Sequence[str] | str | None = None, **common: Any) -> None:
        self.fields = _expand(
            self.DEFAULT if fields is None else fields, self.GROUPS, self.VALID, self.type_name
        )
        super().__init__(**common)

    @property
    def size(self) -> int:
        return len(self.fields)

    @property
    def names(self) -> list[str]:
        return list(self.fields)


@register_observation("odometry")
class OdometryObservation(_FieldObservation):
    """nav_msgs/msg/Odometry -> chosen pose / twist fields.

    Fields: x, y, z (pose.pose.position); qx, qy, qz, qw and roll, pitch, yaw (pose.pose.orientation,
    Z-Y-X Euler angles); linear.x/y/z and angular.x/y/z (twist.twist).  Groups: position,
    quaternion, rpy, linear, angular.  Default: x, y, yaw, linear.x, angular.z.
    """

    type_name = "nav_msgs/msg/Odometry"
    VALID = (*_XYZ, *_QUAT, *_RPY, *(f"linear.{a}" for a in _XYZ), *(f"angular.{a}" for a in _XYZ))
    GROUPS: ClassVar[dict[str, tuple[str, ...]]] = {
        "position": _XYZ,
        "quaternion": _QUAT,
        "rpy": _RPY,
        "linear": tuple(f"linear.{a}" for a in _XYZ),
        "angular": tuple(f"angular.{a}" for a in _XYZ),
    }
    DEFAULT = ("x", "y", "yaw", "linear.x", "angular.z")

    def extract(self, msg: Any) -> np.ndarray:
        pos = get_attr_path(msg, "pose.pose.position", self.type_name)
        q = get_attr_path(msg, "pose.pose.orientation", self.type_name)
        tw = get_attr_path(msg, "twist.twist", self.type_name)
        rpy = None
        out = []
        for f in self.fields:
            if f in _XYZ:
                out.append(getattr(pos, f))
            elif f in _QUAT_ATTR:
                out.append(getattr(q, _QUAT_ATTR[f]))
            elif f in _RPY:
                if rpy is None:
                    rpy = quaternion_to_rpy(q.x, q.y, q.z, q.w, f"{self.type_name} pose.pose.orientation")
                out.append(rpy[_RPY.index(f)])
            else:
                part, axis = f.split(".")
                out.append(getattr(getattr(tw, part), axis))
        return np.asarray(out, dtype=np.float64)


@register_observation("imu")
class ImuObservation(_FieldObservation):
    """sensor_msgs/msg/Imu -> orientation (roll/pitch/yaw or quaternion), angular velocity, acceleration.

    Fields: roll, pitch, yaw, qx, qy, qz, qw, angular_velocity.x/y/z, linear_acceleration.x/y/z.
    Groups: rpy, quaternion, angular_velocity, linear_acceleration.  Default: rpy + angular_velocity.
    Orientation fields raise AdapterError when the IMU says it has no orientation estimate
    (``orientation_covariance[0] == -1``, per the message definition); ``allow_missing_orientation``
    turns that check off.
    """

    type_name = "sensor_msgs/msg/Imu"
    VALID = (
        *_RPY,
        *_QUAT,
        *(f"angular_velocity.{a}" for a in _XYZ),
        *(f"linear_acceleration.{a}" for a in _XYZ),
    )
    GROUPS: ClassVar[dict[str, tuple[str, ...]]] = {
        "rpy": _RPY,
        "quaternion": _QUAT,
        "angular_velocity": tuple(f"angular_velocity.{a}" for a in _XYZ),
        "linear_acceleration": tuple(f"linear_acceleration.{a}" for a in _XYZ),
    }
    DEFAULT = ("rpy", "angular_velocity")

    def __init__(
        self,
        *,
        fields: Sequence[str] | str | None = None,
        allow_missing_orientation: bool = False,
        **common: Any,
    ) -> None:
        self.allow_missing_orientation = bool(allow_missing_orientation)
        super().__init__(fields=fields, **common)

    def extract(self, msg: Any) -> np.ndarray:
        q = get_attr_path(msg, "orientation", self.type_name)
        uses_orientation = any(f in _RPY or f in _QUAT_ATTR for f in self.fields)
        if uses_orientation and not self.allow_missing_orientation:
            cov = get_attr_path(msg, "orientation_covariance", self.type_name)
            if len(cov) and float(cov[0]) == -1.0:
                raise AdapterError(
                    f"{self.type_name}: orientation requested but orientation_covariance[0] == -1 "
                    "(the IMU provides no orientation)"
                )
        rpy = None
        out = []
        for f in self.fields:
            if f in _QUAT_ATTR:
                out.append(getattr(q, _QUAT_ATTR[f]))
            elif f in _RPY:
                if rpy is None:
                    rpy = quaternion_to_rpy(q.x, q.y, q.z, q.w, f"{self.type_name} orientation")
                out.append(rpy[_RPY.index(f)])
            else:
                part, axis = f.split(".")
                out.append(getattr(get_attr_path(msg, part, self.type_name), axis))
        return np.asarray(out, dtype=np.float64)


@register_observation("twist")
class TwistObservation(_FieldObservation):
    """geometry_msgs/msg/Twist -> linear.x/y/z, angular.x/y/z (groups linear, angular; default all six)."""

    type_name = "geometry_msgs/msg/Twist"
    VALID = (*(f"linear.{a}" for a in _XYZ), *(f"angular.{a}" for a in _XYZ))
    GROUPS: ClassVar[dict[str, tuple[str, ...]]] = {
        "linear": tuple(f"linear.{a}" for a in _XYZ),
        "angular": tuple(f"angular.{a}" for a in _XYZ),
    }
    DEFAULT = ("linear", "angular")

    def extract(self, msg: Any) -> np.ndarray:
        out = []
        for f in self.fields:
            part, axis = f.split(".")
            out.append(getattr(get_attr_path(msg, part, self.type_name), axis))
        return np.asarray(out, dtype=np.float64)


# ------------------------------------------------------------------------------ several topics
def concatenate(
    parts: Mapping[str, np.ndarray],
    order: Sequence[str],
    sizes: Mapping[str, int] | None = None,
) -> np.ndarray:
    """Join per-topic arrays into one float64 vector, in ``order``.

    A key of ``order`` missing from ``parts`` is an AdapterError naming it; with ``sizes``, each
    part's length is checked too.  Keys of ``parts`` not in ``order`` are ignored.
    """
    if len(set(order)) != len(order):
        raise AdapterError(f"concatenate: order has duplicates: {list(order)}")
    missing = [k for k in order if k not in parts]
    if missing:
        raise AdapterError(f"concatenate: no array yet for {missing} (have {sorted(parts)})")
    arrays = []
    for k in order:
        a = np.asarray(parts[k], dtype=np.float64).reshape(-1)
        if sizes is not None and k in sizes and a.size != sizes[k]:
            raise AdapterError(f"concatenate: {k!r} has {a.size} values, expected {sizes[k]}")
        arrays.append(a)
    return np.concatenate(arrays) if arrays else np.zeros(0, dtype=np.float64)


class ObservationAssembler:
    """Latest observation per topic, joined in a fixed order.

    ``adapters`` maps a key (typically the topic name) to an observation adapter, in the order the
    parts appear in the joined vector.  Call :meth:`update` from each subscription callback and
    :meth:`vector` when the learner needs an observation (raises AdapterError until every key has
    been seen once; :attr:`ready` tells without raising).
    """

    def __init__(self, adapters: Mapping[str, ObservationAdapter]) -> None:
        if not adapters:
            raise AdapterError("ObservationAssembler needs at least one adapter")
        self.adapters = dict(adapters)
        self.order = list(self.adapters)
        self._latest: dict[str, np.ndarray] = {}

    def update(self, key: str, msg: Any) -> np.ndarray:
        try:
            adapter = self.adapters[key]
        except KeyError:
            raise AdapterError(f"ObservationAssembler: unknown key {key!r} (known: {self.order})") from None
        arr = adapter(msg)
        self._latest[key] = arr
        return arr

    @property
    def ready(self) -> bool:
        return all(k in self._latest for k in self.order)

    def missing(self) -> list[str]:
        return [k for k in self.order if k not in self._latest]

    @property
    def size(self) -> int | None:
        sizes = [a.size for a in self.adapters.values()]
        return None if any(s is None for s in sizes) else sum(sizes)  # type: ignore[misc]

    @property
    def names(self) -> list[str] | None:
        out: list[str] = []
        for k, a in self.adapters.items():
            n = a.names
            if n is None:
                return None
            out.extend(f"{k}:{x}" for x in n)
        return out

    def vector(self) -> np.ndarray:
        sizes = {k: a.size for k, a in self.adapters.items() if a.size is not None}
        return concatenate(self._latest, self.order, sizes)

    def clear(self) -> None:
        self._latest.clear()
