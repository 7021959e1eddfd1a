"""What the clustering node shows of its layers, every ``state_period`` seconds.

* ``clustering_state`` (std_msgs/String, JSON, readable with ``ros2 topic echo``): per layer its
  shape ``[groups, neurons, input dim]``, weights ``w``, thresholds ``theta``, win counts ``wins``
  and neuron traces ``trace``, plus the episode and step.
* ``markers`` (visualization_msgs/MarkerArray, frame ``feast_input``): one sphere per first-layer
  neuron at its weight vector over the ``marker_dims`` input dimensions (the layer's scaled
  [0, 1] input space), its diameter twice the neuron's threshold (the radius of the inputs it
  accepts, eq. 2), its colour from blue (never won) to red (the most wins).  With one WTA group per
  input dimension (``per_dimension``), group ``g``'s neurons sit on the line ``x = g``.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

FRAME = "feast_input"


class StatePublisher:
    def __init__(self, node: Any) -> None:
        from std_msgs.msg import String
        from visualization_msgs.msg import MarkerArray

        from .common import LATCHED_QOS

        self.node = node
        self.state_pub = node.create_publisher(String, "clustering_state", LATCHED_QOS)
        self.marker_pub = node.create_publisher(MarkerArray, "markers", LATCHED_QOS)
        self._String = String
        node.create_timer(node.settings.state_period, self.publish)

    def state(self) -> dict[str, Any]:
        st = self.node.stage
        layers = []
        for (g, n, d), layer in zip(st.shapes, st.layers, strict=True):
            layers.append({"shape": [g, n, d],
                           "w": np.round(layer.w[0], 6).tolist(),
                           "theta": np.round(layer.theta[0], 6).tolist(),
                           "wins": layer.wins[0].tolist(),
                           "trace": np.round(layer.trace[0], 6).tolist()})
        last = self.node.seq.last
        return {"episode": None if last is None else last[0], "step": None if last is None else last[1],
                "schedule_episode": int(st.episode[0]), "layers": layers}

    def markers(self) -> Any:
        from visualization_msgs.msg import Marker, MarkerArray

        st = self.node.stage
        g, n, d = st.shapes[0]
        layer = st.layers[0]
        w, theta, wins = layer.w[0], layer.theta[0], layer.wins[0]
        dims = [k for k in self.node.settings.marker_dims if k < d] if g == 1 else []
        top = max(1, int(wins.max()))
        stamp = self.node.get_clock().now().to_msg()
        out = MarkerArray()
        for gi in range(g):
            for j in range(n):
                m = Marker()
                m.header.frame_id = FRAME
                m.header.stamp = stamp
                m.ns = "layer0" if g == 1 else f"layer0/group{gi}"
                m.id = gi * n + j
                m.type = Marker.SPHERE
                m.action = Marker.ADD
                if g == 1:
                    xyz = [float(w[0, j, k]) for k in dims] + [0.0] * (3 - len(dims))
                else:
                    xyz = [float(gi), float(w[gi, j, 0]), 0.0]
                m.pose.position.x, m.pose.position.y, m.pose.position.z = xyz
                m.pose.orientation.w = 1.0
                size = max(2.0 * float(theta[gi, j]), 0.01)
                m.scale.x = m.scale.y = m.scale.z = size
                heat = float(wins[gi, j]) / top
                m.color.r, m.color.g, m.color.b, m.color.a = heat, 0.2, 1.0 - heat, 0.6
                out.markers.append(m)
        return out

    def publish(self) -> None:
        if self.node.stage is None:
            return
        self.state_pub.publish(self._String(data=json.dumps(self.state())))
        self.marker_pub.publish(self.markers())
