"""The QoS profiles of the nodes' topics (REP 2003)."""

from __future__ import annotations

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)

# REP 2003: reliable for the learning loop (a lost step would stall lock-step), a deep enough
# queue for the few messages in flight; sensor-data QoS for robot observations.
LOOP_QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE,
                      history=HistoryPolicy.KEEP_LAST)
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.TRANSIENT_LOCAL)
INFO_SUB_QOS = QoSProfile(depth=20, reliability=ReliabilityPolicy.RELIABLE,
                          history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""Subscriptions of the set-up topics: one latched message per publisher, and a second process in
a role must not overwrite the first in the queue (it is a conflict to see)."""
EPISODE_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.TRANSIENT_LOCAL)
SENSOR_QOS = qos_profile_sensor_data
