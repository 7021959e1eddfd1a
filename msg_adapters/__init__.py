"""Pure conversions between ROS 2 messages and numpy arrays, with a small registry.

* observation adapters: message -> 1-D float64 array (``observations``),
* reward adapters: Float32 / Float64 / Int32 / Int64 -> float (``rewards``),
* action adapters: discrete action index(es) <-> message (``actions``),
* episode ends and the neutral command (``ends``).

Nothing in this package imports rclpy, and importing it needs no ROS message package: an
adapter imports the message module it needs only when it builds a message or is asked for
``msg_type()`` (reading a message works on any object with the right fields).  See README.md
in this folder for the table of adapters and options.
"""

from msg_adapters import actions, ends, observations, rewards
from msg_adapters._util import import_message
from msg_adapters.actions import (
    ActionAdapter,
    Float32MultiArrayAction,
    Float64MultiArrayAction,
    Int32Action,
    Int32MultiArrayAction,
    Int64Action,
    TwistTableAction,
)
from msg_adapters.ends import ObservationLimits, RewardCondition, neutral_command
from msg_adapters.errors import AdapterError, MessagePackageMissing, UnknownAdapterError
from msg_adapters.observations import (
    Float32MultiArrayObservation,
    Float64MultiArrayObservation,
    ImuObservation,
    JointStateObservation,
    ObservationAdapter,
    ObservationAssembler,
    OdometryObservation,
    TwistObservation,
    concatenate,
)
from msg_adapters.registry import (
    Registry,
    available,
    build_action_adapter,
    build_observation_adapter,
    build_reward_adapter,
    get_action_adapter,
    get_observation_adapter,
    get_reward_adapter,
    register_action,
    register_observation,
    register_reward,
)
from msg_adapters.rewards import Float32Reward, Float64Reward, Int32Reward, Int64Reward, RewardAdapter

__all__ = [
    "ActionAdapter",
    "AdapterError",
    "Float32MultiArrayAction",
    "Float32MultiArrayObservation",
    "Float32Reward",
    "Float64MultiArrayAction",
    "Float64MultiArrayObservation",
    "Float64Reward",
    "ImuObservation",
    "Int32Action",
    "Int32MultiArrayAction",
    "Int32Reward",
    "Int64Action",
    "Int64Reward",
    "JointStateObservation",
    "MessagePackageMissing",
    "ObservationAdapter",
    "ObservationAssembler",
    "ObservationLimits",
    "OdometryObservation",
    "Registry",
    "RewardAdapter",
    "RewardCondition",
    "TwistObservation",
    "TwistTableAction",
    "UnknownAdapterError",
    "actions",
    "available",
    "build_action_adapter",
    "build_observation_adapter",
    "build_reward_adapter",
    "concatenate",
    "ends",
    "get_action_adapter",
    "get_observation_adapter",
    "get_reward_adapter",
    "import_message",
    "neutral_command",
    "observations",
    "register_action",
    "register_observation",
    "register_reward",
    "rewards",
]
