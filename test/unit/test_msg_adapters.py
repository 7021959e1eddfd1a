"""msg_adapters: message <-> numpy conversions and the adapter registry.

Tests using real ROS message classes take the ``msgs`` fixture, which skips them (via
pytest.importorskip) where the ROS message wheels are not installed; the registry, error and
"importable without ROS" tests run everywhere.
"""

import math
import subprocess
import sys
import textwrap
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import msg_adapters as ma
from msg_adapters import AdapterError, UnknownAdapterError

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def msgs():
    std = pytest.importorskip("std_msgs.msg")
    sensor = pytest.importorskip("sensor_msgs.msg")
    geometry = pytest.importorskip("geometry_msgs.msg")
    nav = pytest.importorskip("nav_msgs.msg")
    return SimpleNamespace(std=std, sensor=sensor, geometry=geometry, nav=nav)


def quat_from_rpy(roll, pitch, yaw):
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


# ------------------------------------------------------------------------------ registry
def test_available_lists_every_builtin_adapter():
    av = ma.available()
    assert av["observation"] == [
        "float32_multi_array",
        "float64_multi_array",
        "imu",
        "joint_state",
        "odometry",
        "twist",
    ]
    assert av["reward"] == ["float32", "float64", "int32", "int64"]
    assert av["action"] == [
        "float32_multi_array",
        "float64_multi_array",
        "int32",
        "int32_multi_array",
        "int64",
        "twist_table",
    ]


def test_lookup_by_name_and_by_ros_type():
    assert ma.get_observation_adapter("joint_state") is ma.JointStateObservation
    assert ma.get_observation_adapter("sensor_msgs/msg/JointState") is ma.JointStateObservation
    assert ma.get_action_adapter("int32") is ma.Int32Action
    assert ma.get_reward_adapter("std_msgs/msg/Float64") is ma.Float64Reward
    # Float32MultiArray is both an observation and an action type: each registry resolves its own
    assert ma.get_action_adapter("std_msgs/msg/Float32MultiArray") is ma.Float32MultiArrayAction


def test_unknown_name_is_a_key_error_listing_known_names():
    with pytest.raises(UnknownAdapterError) as ei:
        ma.get_observation_adapter("jointstate")
    err = ei.value
    assert isinstance(err, KeyError)
    msg = str(err)
    assert "'jointstate'" in msg and "joint_state" in msg and "odometry" in msg
    assert not msg.startswith('"')  # not KeyError's repr-quoting
    with pytest.raises(KeyError, match="twist_table"):
        ma.get_action_adapter("nope")


def test_register_decorators_on_a_private_registry():
    reg = ma.Registry("observation")

    @reg.register("const")
    class Const(ma.ObservationAdapter):
        type_name = "std_msgs/msg/Empty"

        def __init__(self, *, value: float = 1.0, **common):
            self.value = value
            super().__init__(**common)

        @property
        def size(self):
            return 1

        def extract(self, msg):
            return [self.value]

    assert reg.names() == ["const"] and Const.adapter_name == "const"
    assert reg.build("const", value=2.5)(object()).tolist() == [2.5]
    with pytest.raises(ValueError, match="already registered"):
        reg.register("const")(type("Other", (), {}))
    reg.unregister("const")
    assert "const" not in reg


def test_module_level_register_and_get():
    @ma.register_action("test_only_action")
    class TestOnly(ma.Int64Action):
        pass

    try:
        assert ma.get_action_adapter("test_only_action") is TestOnly
        assert "test_only_action" in ma.available()["action"]
    finally:
        ma.registry.ACTIONS.unregister("test_only_action")
    assert "test_only_action" not in ma.available()["action"]


def test_build_rejects_unknown_options_listing_accepted_ones():
    with pytest.raises(AdapterError, match=r"unknown option\(s\) \['joint'\].*'joints'"):
        ma.build_observation_adapter("joint_state", joint=["a"])
    a = ma.build_observation_adapter("joint_state", joints=["a"], fields=["velocity"])
    assert a.size == 1 and a.names == ["a.velocity"]
    # options are collected through the **common chain of the base classes
    imu = ma.build_observation_adapter("imu", fields="rpy", nonfinite="zero", allow_missing_orientation=True)
    assert imu.size == 3 and imu.nonfinite == "zero"
    with pytest.raises(AdapterError, match=r"\['foo'\].*'allow_missing_orientation'.*'nonfinite'"):
        ma.build_observation_adapter("imu", foo=1)


def test_adapter_error_is_value_error():
    assert issubclass(AdapterError, ValueError)
    assert issubclass(ma.MessagePackageMissing, ImportError)


# ------------------------------------------------------------------------------ no ROS needed
def test_importable_and_usable_without_rclpy_or_message_packages():
    code = textwrap.dedent(
        """
        import sys
        from types import SimpleNamespace as NS
        BLOCK = ("rclpy", "std_msgs", "sensor_msgs", "geometry_msgs", "nav_msgs")

        class Blocker:
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] in BLOCK:
                    raise ImportError(f"blocked {name}")
                return None

        sys.meta_path.insert(0, Blocker())
        import msg_adapters as ma
        js = ma.JointStateObservation(joints=["b"], fields=["position", "velocity"])
        print(js(NS(name=["a", "b"], position=[1.0, 2.0], velocity=[3.0, 4.0], effort=[])).tolist())
        print(ma.Float64Reward()(NS(data=1.5)))
        print(ma.Int32Action(n_actions=3).decode(NS(data=2)).tolist())
        try:
            ma.Int32Action(n_actions=3).encode(1)
        except ma.MessagePackageMissing as e:
            print("missing:", "ros-std-msgs" in str(e))
        print(sorted(m for m in sys.modules if m.split(".")[0] in BLOCK))
        """
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60, check=True
    ).stdout.split("\n")
    assert out[:5] == ["[2.0, 4.0]", "1.5", "[2]", "missing: True", "[]"]


def test_duck_typed_messages_work_for_reading():
    odo = ma.OdometryObservation(fields=["x", "linear.x"])
    msg = SimpleNamespace(
        pose=SimpleNamespace(
            pose=SimpleNamespace(
                position=SimpleNamespace(x=1.0, y=0.0, z=0.0),
                orientation=SimpleNamespace(x=0.0, y=0.0, z=0.0, w=1.0),
            )
        ),
        twist=SimpleNamespace(
            twist=SimpleNamespace(
                linear=SimpleNamespace(x=0.5, y=0.0, z=0.0), angular=SimpleNamespace(x=0.0, y=0.0, z=0.0)
            )
        ),
    )
    assert odo(msg).tolist() == [1.0, 0.5]
    with pytest.raises(AdapterError, match="expected a nav_msgs/msg/Odometry message, got SimpleNamespace"):
        odo(SimpleNamespace(data=[1.0]))


# ------------------------------------------------------------------------------ multi arrays
@pytest.mark.ros
@pytest.mark.parametrize("cls_name", ["Float32MultiArray", "Float64MultiArray"])
def test_multi_array_observation(msgs, cls_name):
    cls = getattr(msgs.std, cls_name)
    adapter_cls = ma.get_observation_adapter(f"std_msgs/msg/{cls_name}")
    assert adapter_cls().msg_type() is cls
    msg = cls(data=[0.5, -1.25, 3.0])
    out = adapter_cls()(msg)
    assert out.dtype == np.float64 and out.shape == (3,)
    np.testing.assert_array_equal(out, [0.5, -1.25, 3.0])

    fixed = adapter_cls(expected_length=3)
    assert fixed.size == 3 and fixed.names == ["data[0]", "data[1]", "data[2]"]
    np.testing.assert_array_equal(fixed(msg), out)
    with pytest.raises(AdapterError, match="expected 4 values, got 3"):
        adapter_cls(expected_length=4)(msg)

    np.testing.assert_array_equal(adapter_cls(indices=[2, 0])(msg), [3.0, 0.5])
    with pytest.raises(AdapterError, match=r"indices \[5\] out of range"):
        adapter_cls(indices=[5])(msg)
    with pytest.raises(AdapterError, match="out of range for expected_length=3"):
        adapter_cls(expected_length=3, indices=[3])

    padded = cls(data=[9.0, 9.0, 1.0, 2.0])
    padded.layout.data_offset = 2
    np.testing.assert_array_equal(adapter_cls(expected_length=2)(padded), [1.0, 2.0])


@pytest.mark.ros
def test_nonfinite_policies(msgs):
    msg = msgs.std.Float64MultiArray(data=[1.0, float("nan"), float("inf")])
    with pytest.raises(AdapterError, match=r"non-finite value\(s\) at data\[1\], data\[2\]"):
        ma.Float64MultiArrayObservation(expected_length=3)(msg)
    with pytest.raises(AdapterError, match="non-finite"):
        ma.Float64MultiArrayObservation()(msg)  # raise is the default
    kept = ma.Float64MultiArrayObservation(nonfinite="keep")(msg)
    assert np.isnan(kept[1]) and np.isinf(kept[2])
    np.testing.assert_array_equal(ma.Float64MultiArrayObservation(nonfinite="zero")(msg), [1.0, 0.0, 0.0])
    with pytest.raises(AdapterError, match="nonfinite='ignore' is not one of"):
        ma.Float64MultiArrayObservation(nonfinite="ignore")


@pytest.mark.ros
def test_bounds_raise_or_clip(msgs):
    msg = msgs.std.Float32MultiArray(data=[0.5, 2.0])
    with pytest.raises(AdapterError, match=r"data\[1\]=2.0 outside \[-1.0, 1.0\]"):
        ma.Float32MultiArrayObservation(expected_length=2, low=-1.0, high=1.0)(msg)
    clip = ma.Float32MultiArrayObservation(low=[-1.0, 0.0], high=[1.0, 1.5], out_of_range="clip")
    np.testing.assert_array_equal(clip(msg), [0.5, 1.5])
    with pytest.raises(AdapterError, match=r"low .* exceeds high"):
        ma.Float32MultiArrayObservation(low=1.0, high=0.0)
    with pytest.raises(AdapterError, match="has 3 entries, the adapter produces 2"):
        ma.Float32MultiArrayObservation(expected_length=2, low=[0.0, 0.0, 0.0])


# ------------------------------------------------------------------------------ JointState
@pytest.mark.ros
def test_joint_state_selects_joints_and_fields_in_configured_order(msgs):
    msg = msgs.sensor.JointState(
        name=["wrist", "shoulder", "elbow"],
        position=[0.3, 0.1, 0.2],
        velocity=[3.0, 1.0, 2.0],
        effort=[30.0, 10.0, 20.0],
    )
    by_field = ma.JointStateObservation(joints=["shoulder", "elbow"], fields=["velocity", "position"])
    np.testing.assert_array_equal(by_field(msg), [1.0, 2.0, 0.1, 0.2])
    assert by_field.names == ["shoulder.velocity", "elbow.velocity", "shoulder.position", "elbow.position"]
    by_joint = ma.JointStateObservation(
        joints=["elbow", "wrist"], fields=["position", "effort"], layout="by_joint"
    )
    np.testing.assert_array_equal(by_joint(msg), [0.2, 20.0, 0.3, 30.0])
    assert by_joint.names[:2] == ["elbow.position", "elbow.effort"]
    # a message with another joint order still maps by name (the index cache is refreshed)
    msg2 = msgs.sensor.JointState(name=["elbow", "shoulder"], position=[2.2, 1.1], velocity=[], effort=[])
    np.testing.assert_array_equal(ma.JointStateObservation(joints=["shoulder", "elbow"])(msg2), [1.1, 2.2])
    np.testing.assert_array_equal(
        by_field(
            msgs.sensor.JointState(name=["elbow", "shoulder"], position=[2.0, 1.0], velocity=[5.0, 4.0])
        ),
        [4.0, 5.0, 1.0, 2.0],
    )


@pytest.mark.ros
def test_joint_state_errors_name_the_joint(msgs):
    msg = msgs.sensor.JointState(name=["a", "b"], position=[1.0, 2.0], velocity=[1.0])
    with pytest.raises(AdapterError, match=r"joint\(s\) \['c'\] not in message \(it has \['a', 'b'\]\)"):
        ma.JointStateObservation(joints=["a", "c"])(msg)
    with pytest.raises(
        AdapterError, match=r"'velocity' has 1 entries for 2 names; no velocity for joint\(s\) \['b'\]"
    ):
        ma.JointStateObservation(joints=["b"], fields=["velocity"])(msg)
    np.testing.assert_array_equal(ma.JointStateObservation(joints=["a"], fields=["velocity"])(msg), [1.0])
    msg.position = [1.0, float("nan")]
    with pytest.raises(AdapterError, match=r"non-finite value\(s\) at b.position"):
        ma.JointStateObservation(joints=["a", "b"])(msg)
    for bad in (
        {"joints": []},
        {"joints": "a"},
        {"joints": ["a", "a"]},
        {"joints": ["a"], "fields": ["pos"]},
        {"joints": ["a"], "fields": ["position", "position"]},
        {"joints": ["a"], "layout": "rows"},
    ):
        with pytest.raises(AdapterError):
            ma.JointStateObservation(**bad)


# ------------------------------------------------------------------------------ Odometry / Imu / Twist
@pytest.mark.ros
def test_odometry_fields(msgs):
    msg = msgs.nav.Odometry()
    msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z = 1.0, 2.0, 3.0
    qx, qy, qz, qw = quat_from_rpy(0.1, -0.2, 0.7)
    o = msg.pose.pose.orientation
    o.x, o.y, o.z, o.w = qx, qy, qz, qw
    msg.twist.twist.linear.x, msg.twist.twist.angular.z = 0.4, -0.3
    default = ma.OdometryObservation()
    assert default.names == ["x", "y", "yaw", "linear.x", "angular.z"]
    np.testing.assert_allclose(default(msg), [1.0, 2.0, 0.7, 0.4, -0.3], atol=1e-12)
    full = ma.OdometryObservation(fields=["position", "rpy", "quaternion", "angular"])
    assert full.size == 13
    np.testing.assert_allclose(full(msg)[:6], [1.0, 2.0, 3.0, 0.1, -0.2, 0.7], atol=1e-12)
    np.testing.assert_allclose(full(msg)[6:10], [qx, qy, qz, qw])
    with pytest.raises(AdapterError, match=r"unknown field\(s\) \['heading'\]; valid fields: .*'yaw'"):
        ma.OdometryObservation(fields=["x", "heading"])
    with pytest.raises(AdapterError, match="repeat"):
        ma.OdometryObservation(fields=["position", "x"])
    o.x = o.y = o.z = o.w = 0.0
    with pytest.raises(AdapterError, match=r"has norm 0\.0"):
        default(msg)
    np.testing.assert_allclose(ma.OdometryObservation(fields=["x", "qw"])(msg), [1.0, 0.0])


@pytest.mark.ros
def test_yaw_of_unnormalised_quaternion_and_wraparound(msgs):
    msg = msgs.nav.Odometry()
    qx, qy, qz, qw = quat_from_rpy(0.0, 0.0, 3.0)
    o = msg.pose.pose.orientation
    o.x, o.y, o.z, o.w = 2 * qx, 2 * qy, 2 * qz, 2 * qw
    assert ma.OdometryObservation(fields=["yaw"])(msg)[0] == pytest.approx(3.0)
    qx, qy, qz, qw = quat_from_rpy(0.0, 0.0, -3.0)
    o.x, o.y, o.z, o.w = qx, qy, qz, qw
    assert ma.OdometryObservation(fields=["yaw"])(msg)[0] == pytest.approx(-3.0)


@pytest.mark.ros
def test_imu(msgs):
    msg = msgs.sensor.Imu()
    qx, qy, qz, qw = quat_from_rpy(0.3, 0.2, -1.0)
    msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = qx, qy, qz, qw
    msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = 0.01, 0.02, 0.03
    msg.linear_acceleration.z = 9.81
    default = ma.ImuObservation()
    assert default.names == [
        "roll",
        "pitch",
        "yaw",
        "angular_velocity.x",
        "angular_velocity.y",
        "angular_velocity.z",
    ]
    np.testing.assert_allclose(default(msg), [0.3, 0.2, -1.0, 0.01, 0.02, 0.03], atol=1e-12)
    quat = ma.ImuObservation(fields=["quaternion", "linear_acceleration.z"])
    np.testing.assert_allclose(quat(msg), [qx, qy, qz, qw, 9.81])
    msg.orientation_covariance[0] = -1.0  # "no orientation estimate"
    with pytest.raises(AdapterError, match=r"orientation_covariance\[0\] == -1"):
        default(msg)
    np.testing.assert_allclose(ma.ImuObservation(fields=["linear_acceleration"])(msg), [0.0, 0.0, 9.81])
    assert ma.ImuObservation(allow_missing_orientation=True)(msg).size == 6
    msg.angular_velocity.x = float("inf")
    with pytest.raises(AdapterError, match=r"angular_velocity.x"):
        ma.ImuObservation(fields=["angular_velocity"])(msg)


@pytest.mark.ros
def test_twist_observation(msgs):
    t = msgs.geometry.Twist()
    t.linear.x, t.linear.y, t.angular.z = 1.0, 2.0, 3.0
    np.testing.assert_array_equal(ma.TwistObservation()(t), [1.0, 2.0, 0.0, 0.0, 0.0, 3.0])
    np.testing.assert_array_equal(ma.TwistObservation(fields=["angular.z", "linear.x"])(t), [3.0, 1.0])
    assert ma.TwistObservation().msg_type() is msgs.geometry.Twist


# ------------------------------------------------------------------------------ several topics
def test_concatenate_in_configured_order():
    parts = {"/odom": np.array([1.0, 2.0]), "/joints": np.array([3.0]), "/extra": np.array([9.0])}
    out = ma.concatenate(parts, ["/joints", "/odom"])
    assert out.dtype == np.float64
    np.testing.assert_array_equal(out, [3.0, 1.0, 2.0])
    with pytest.raises(AdapterError, match=r"no array yet for \['/imu'\]"):
        ma.concatenate(parts, ["/odom", "/imu"])
    with pytest.raises(AdapterError, match="'/odom' has 2 values, expected 3"):
        ma.concatenate(parts, ["/odom"], sizes={"/odom": 3})
    with pytest.raises(AdapterError, match="duplicates"):
        ma.concatenate(parts, ["/odom", "/odom"])


@pytest.mark.ros
def test_observation_assembler(msgs):
    asm = ma.ObservationAssembler(
        {
            "/joint_states": ma.JointStateObservation(joints=["j"], fields=["position", "velocity"]),
            "/cmd_vel": ma.TwistObservation(fields=["linear.x"]),
        }
    )
    assert asm.size == 3 and asm.names == [
        "/joint_states:j.position",
        "/joint_states:j.velocity",
        "/cmd_vel:linear.x",
    ]
    assert not asm.ready and asm.missing() == ["/joint_states", "/cmd_vel"]
    t = msgs.geometry.Twist()
    t.linear.x = 0.5
    asm.update("/cmd_vel", t)
    with pytest.raises(AdapterError, match="/joint_states"):
        asm.vector()
    asm.update("/joint_states", msgs.sensor.JointState(name=["j"], position=[1.0], velocity=[2.0]))
    assert asm.ready
    np.testing.assert_array_equal(asm.vector(), [1.0, 2.0, 0.5])
    with pytest.raises(AdapterError, match="unknown key '/imu'"):
        asm.update("/imu", t)
    asm.clear()
    assert not asm.ready


# ------------------------------------------------------------------------------ rewards
@pytest.mark.ros
@pytest.mark.parametrize("name", ["float32", "float64"])
def test_rewards(msgs, name):
    cls = getattr(msgs.std, name.capitalize())
    r = ma.build_reward_adapter(name)
    assert r.msg_type() is cls
    v = r(cls(data=-1.5))
    assert type(v) is float and v == -1.5
    assert ma.build_reward_adapter(name, scale=2.0, offset=1.0)(cls(data=0.25)) == 1.5
    for bad in (float("nan"), float("inf"), -float("inf")):
        with pytest.raises(AdapterError, match="non-finite reward"):
            r(cls(data=bad))
    assert ma.build_reward_adapter(name, nonfinite="zero")(cls(data=float("nan"))) == 0.0
    with pytest.raises(AdapterError, match="scale"):
        ma.build_reward_adapter(name, scale=float("nan"))


# ------------------------------------------------------------------------------ actions
@pytest.mark.ros
@pytest.mark.parametrize(("name", "cls_name"), [("int32", "Int32"), ("int64", "Int64")])
def test_scalar_int_actions_round_trip(msgs, name, cls_name):
    a = ma.build_action_adapter(name, n_actions=3)
    assert a.n_actions == (3,) and a.n_groups == 1
    for action in (2, np.int64(2), np.int32(2), np.array(2), np.array([2])):
        msg = a(action)
        assert type(msg) is getattr(msgs.std, cls_name)
        assert type(msg.data) is int and msg.data == 2
    np.testing.assert_array_equal(a.decode(getattr(msgs.std, cls_name)(data=1)), [1])
    for bad in (3, -1, np.array([0, 1])):
        with pytest.raises(AdapterError):
            a(bad)
    with pytest.raises(AdapterError, match="outside \\[0, 2\\]"):
        a.decode(getattr(msgs.std, cls_name)(data=3))
    with pytest.raises(AdapterError, match="one action group"):
        ma.build_action_adapter(name, n_actions=[2, 2])


def test_actions_must_be_integers():
    a = ma.Int64Action(n_actions=5)
    for bad in (1.0, np.float64(1.0), np.array([1.0]), True, np.bool_(True), "1", None):
        with pytest.raises(AdapterError):
            a.validate(bad)
    for bad in (0, -2, 1.5, True, [], None, [3, 0]):
        with pytest.raises(AdapterError, match="n_actions"):
            ma.Int64Action(n_actions=bad)
    with pytest.raises(AdapterError, match="do not fit"):
        ma.Int32Action(n_actions=2**31 + 1)


@pytest.mark.ros
@pytest.mark.parametrize("name", ["int32_multi_array", "float32_multi_array", "float64_multi_array"])
def test_multi_array_actions(msgs, name):
    a = ma.build_action_adapter(name, n_actions=[3, 2, 4])
    msg = a(np.array([2, 0, 3]))
    assert type(msg) is a.msg_type()
    assert list(msg.data) == [2, 0, 3]
    assert [(d.label, d.size, d.stride) for d in msg.layout.dim] == [("actions", 3, 3)]
    np.testing.assert_array_equal(a.decode(msg), [2, 0, 3])
    assert a.decode(msg).dtype == np.int64
    with pytest.raises(AdapterError, match=r"action 2 \(group 1\) outside \[0, 1\]"):
        a(np.array([0, 2, 0]))
    with pytest.raises(AdapterError, match="expected 3 action"):
        a(np.array([0, 1]))
    wrong = a.msg_type()(data=[0, 1])
    with pytest.raises(AdapterError, match="expected 3 action"):
        a.decode(wrong)
    out_of_range = a.msg_type()(data=[0, 1, 4])
    with pytest.raises(AdapterError, match=r"action 4 \(group 2\) outside \[0, 3\]"):
        a.decode(out_of_range)


@pytest.mark.ros
def test_float_multi_array_decode_rejects_non_integral_values(msgs):
    a = ma.Float64MultiArrayAction(n_actions=[3])
    with pytest.raises(AdapterError, match="not an integer"):
        a.decode(msgs.std.Float64MultiArray(data=[1.5]))
    with pytest.raises(AdapterError, match="not an integer"):
        a.decode(msgs.std.Float64MultiArray(data=[float("nan")]))


@pytest.mark.ros
def test_twist_table_action(msgs):
    table = [[0.2, 0.0], [0.0, 0.5], [0.0, -0.5]]
    a = ma.build_action_adapter("twist_table", table=table)
    assert a.n_actions == (3,)
    t = a(np.int64(1))
    assert type(t) is msgs.geometry.Twist
    assert (t.linear.x, t.linear.y, t.angular.x, t.angular.z) == (0.0, 0.0, 0.0, 0.5)
    assert a.command(0) == {"linear.x": 0.2, "angular.z": 0.0}
    for i in range(3):
        np.testing.assert_array_equal(a.decode(a(i)), [i])
    with pytest.raises(AdapterError, match=r"action 3 outside \[0, 2\]"):
        a(3)
    with pytest.raises(AdapterError, match="matches no row"):
        a.decode(msgs.geometry.Twist())
    vy = ma.TwistTableAction(table=[[0.1], [-0.1]], fields=["linear.y"], n_actions=2)
    assert vy(1).linear.y == -0.1
    for bad in (
        {"table": []},
        {"table": [[0.1, 0.2, 0.3]]},
        {"table": [[0.1, float("nan")]]},
        {"table": [[0.1, 0.2]], "fields": ["linear.w", "angular.z"]},
        {"table": [[0.1, 0.2]], "n_actions": 2},
    ):
        with pytest.raises(AdapterError):
            ma.TwistTableAction(**bad)


@pytest.mark.ros
# rclpy's first type-support load imports lark-parser, which imports the deprecated sre_parse
@pytest.mark.filterwarnings("ignore:module 'sre_:DeprecationWarning")
def test_built_messages_serialize_and_round_trip(msgs):
    """What the action adapters build is a valid message for the middleware (CDR round trip)."""
    ser = pytest.importorskip("rclpy.serialization")
    cases = [
        (ma.Int32Action(n_actions=4), 3),
        (ma.Int64Action(n_actions=4), np.int64(1)),
        (ma.Int32MultiArrayAction(n_actions=[3, 5]), np.array([2, 4])),
        (ma.Float32MultiArrayAction(n_actions=[3, 5]), np.array([1, 0])),
        (ma.Float64MultiArrayAction(n_actions=[3, 5]), np.array([0, 3])),
        (ma.TwistTableAction(table=[[0.2, 0.0], [0.0, 0.5]]), 1),
    ]
    for adapter, action in cases:
        msg = adapter(action)
        back = ser.deserialize_message(ser.serialize_message(msg), type(msg))
        assert back == msg
        np.testing.assert_array_equal(adapter.decode(back), np.atleast_1d(action))
