"""Loop messages as bytes: the fixed CDR prefix of each topic's multi-array, decoding, layouts.

A loop topic's messages differ only in their numbers, so the nodes publish them as pre-serialized
bytes and read them from raw subscriptions (:class:`Codec`); a message that does not fit the
fast path is deserialized the ordinary way, and bytes that cannot be deserialized at all are a
:class:`~feast_rl_ros.nodes.protocol.ProtocolError`, never a crash.
"""

from __future__ import annotations

import array
import struct
from typing import Any

from std_msgs.msg import Float64MultiArray, Int64MultiArray, MultiArrayDimension, MultiArrayLayout

from .protocol import ProtocolError


def _cdr_prefix(label: str, n: int) -> bytes:
    """The CDR (little-endian XCDR1) bytes of a one-dimension multi-array with ``n`` 8-byte
    elements, up to its data, with zeroed padding (rclpy's serializer leaves padding bytes
    unset, so its output differs between processes)."""
    body = bytearray(struct.pack("<I", 1))  # one MultiArrayDimension
    lab = label.encode() + b"\0"
    body += struct.pack("<I", len(lab)) + lab
    body += bytes(-len(body) % 4)
    body += struct.pack("<III", n, n, 0)  # size, stride, data_offset
    body += struct.pack("<I", n)  # data length
    body += bytes(-len(body) % 8)
    return b"\x00\x01\x00\x00" + bytes(body)


class Codec:
    """Serialized (CDR) loop messages of a fixed length, without building Python messages.

    A loop topic's messages differ only in their numbers, so the bytes up to the numbers are
    computed once and each message is ``prefix + numbers``: published as bytes, and read back
    from a raw subscription by slicing.  A message that does not match the prefix (another
    sender's padding, another length or label) is deserialized the ordinary way.
    """

    def __init__(self, msg_type: type, label: str, n: int) -> None:
        from rclpy.serialization import deserialize_message

        self.msg_type = msg_type
        self.label = label
        self.code = "d" if msg_type is Float64MultiArray else "q"
        self.n = n
        self.layout = layout(label, n)
        self.prefix: bytes | None = _cdr_prefix(label, n)
        self.size = len(self.prefix) + 8 * n
        try:  # check the hand-made bytes against the real deserializer once
            probe = deserialize_message(self.encode(list(range(n))), msg_type)
            ok = (list(probe.data) == list(range(n)) and len(probe.layout.dim) == 1
                  and probe.layout.dim[0].label == label and probe.layout.dim[0].size == n)
        except Exception:
            ok = False
        if not ok:
            self.prefix = None  # slow but safe: ordinary messages

    def encode(self, values: list) -> bytes | Any:
        if self.prefix is None:
            return self.msg_type(layout=self.layout, data=array.array(self.code, values))
        return self.prefix + array.array(self.code, values).tobytes()

    def decode(self, raw: bytes) -> Any:
        """The message's numbers (an ``array.array``).

        Raises :class:`~feast_rl_ros.nodes.protocol.ProtocolError` for a message whose layout
        names other fields (another topic's message, or a two-dimensional array); an empty
        layout (``ros2 topic pub`` without one) is accepted, the fields are then taken in the
        documented order."""
        if self.prefix is not None and len(raw) == self.size and raw.startswith(self.prefix):
            out = array.array(self.code)
            out.frombytes(raw[self.size - 8 * self.n:])
            return out
        return check_layout(deserialize(raw, self.msg_type), self.label)


def deserialize(raw: bytes, msg_type: type) -> Any:
    """A message from its serialized bytes; undecodable bytes are a :class:`ProtocolError`."""
    from rclpy.serialization import deserialize_message

    try:
        return deserialize_message(raw, msg_type)
    except Exception as exc:  # rclpy raises RMWError and others for malformed bytes
        raise ProtocolError(f"undecodable message ({len(raw)} bytes):"
                            f" {str(exc).splitlines()[0][:80]}", "undecodable") from None


def check_layout(msg: Any, label: str) -> Any:
    """``msg.data`` if ``msg.layout`` is empty or one dimension labelled ``label``."""
    dims = msg.layout.dim
    if dims and (len(dims) != 1 or dims[0].label != label):
        got = ", ".join(f"'{d.label[:60]}' ({d.size})" for d in dims[:4])
        raise ProtocolError(f"layout {got} does not match this topic's '{label}'", "layout")
    return msg.data


def layout(label: str, n: int) -> MultiArrayLayout:
    """``layout.dim[0]`` names the fields of a loop message (shared by every message of a topic)."""
    return MultiArrayLayout(dim=[MultiArrayDimension(label=label, size=n, stride=n)], data_offset=0)


def floats(lay: MultiArrayLayout, values: list[float]) -> Float64MultiArray:
    return Float64MultiArray(layout=lay, data=array.array("d", values))


def ints(lay: MultiArrayLayout, values: list[int]) -> Int64MultiArray:
    return Int64MultiArray(layout=lay, data=array.array("q", values))


