"""Which Fast DDS transports a node process asks for, and what it finds it uses.

Fast DDS's shared-memory transport shares locks between processes: a peer stopped while it holds
one (SIGSTOP, a debugger, a swapped-out process) held the bridge's ``publish()`` for up to ~1 s
with Python's GIL held, so neither its watchdog timer nor any thread of it could send the robot
the neutral command (``bench/tools/pause_stress.py``: 3 and 11 holds in 60 pauses with shared
memory, 0 over UDP; docs/ros.md, "What held the bridge").  So a node asks for UDPv4 only:

* by default ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``;
* under ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` rmw_fastrtps puts shared memory back
  whatever that variable or a profiles file says; the same meaning without shared memory is a
  Fast DDS profile of one UDPv4 transport bound to 127.0.0.1 (:data:`LOOPBACK_PROFILE`, with
  the range variable taken out of this process's environment), not used for now
  (:data:`LOCALHOST_PLAN`): LOCALHOST keeps shared memory, said in one INFO line.

The user's own choice stands: ``FASTDDS_BUILTIN_TRANSPORTS`` given (``DEFAULT`` brings shared
memory back), a profiles file (``FASTDDS_DEFAULT_PROFILES_FILE``), another middleware.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, MutableMapping

SHM_PREFIXES = ("/dev/shm/fastdds_", "/dev/shm/fastrtps_")  # Fast DDS 3 (Kilted), 2.x (Jazzy)
PROFILE_VARS = ("FASTDDS_DEFAULT_PROFILES_FILE", "FASTRTPS_DEFAULT_PROFILES_FILE")
LOOPBACK_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>feast_rl_ros_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
        <maxInitialPeersRange>32</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="feast_rl_ros_loopback" is_default_profile="true">
      <rtps>
        <userTransports><transport_id>feast_rl_ros_loopback</transport_id></userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
"""
"""UDPv4 on the loopback only: what LOCALHOST means, without shared memory."""


LOCALHOST_PLAN: str | None = None
"""Under LOCALHOST: None, shared memory as rmw_fastrtps sets it.  ``"loopback"`` (the profile
above) removed every hold (``pause_stress.py --pauses 40`` under LOCALHOST: 0) and passed the
paused-learner test 20 of 20 beside two hogs, but nodes on it and processes on rmw_fastrtps's
own LOCALHOST transports sometimes do not find each other at start: without the initial peers
one round in 20 of that test (a learner that never drove the robot), with them one of two
rounds of all robot tests (the bridge waited 30 s for ``clustering_info``).  Until discovery
between the two is understood, LOCALHOST keeps the middleware's own transports."""


def plan(environ: MutableMapping[str, str]) -> str | None:
    """What to ask for: ``"udp"``, ``"loopback"`` (LOCALHOST) or None (the user chose)."""
    rmw = environ.get("RMW_IMPLEMENTATION", "") or "rmw_fastrtps_cpp"
    if not rmw.startswith("rmw_fastrtps") or environ.get("FASTDDS_BUILTIN_TRANSPORTS"):
        return None
    if any(environ.get(var) for var in PROFILE_VARS):
        return None
    if environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "").upper() == "LOCALHOST":
        return LOCALHOST_PLAN
    return "udp"


def prepare(environ: MutableMapping[str, str] = os.environ) -> tuple[str | None, str | None]:
    """Before ``rclpy.init``: set ``environ`` as :func:`plan` says.  Returns (what was asked,
    the profile file written, which the caller removes once its node exists)."""
    kind = plan(environ)
    if kind == "udp":
        environ["FASTDDS_BUILTIN_TRANSPORTS"] = "UDPv4"
        return "UDPv4", None
    if kind == "loopback":
        fd, path = tempfile.mkstemp(prefix="feast_rl_ros_dds_", suffix=".xml")
        with os.fdopen(fd, "w") as f:
            f.write(LOOPBACK_PROFILE)
        environ["FASTDDS_DEFAULT_PROFILES_FILE"] = path
        del environ["ROS_AUTOMATIC_DISCOVERY_RANGE"]
        return "UDPv4 on 127.0.0.1", path
    return None, None


def shared_memory_in_use(maps: str = "/proc/self/maps") -> bool | None:
    """Whether this process has Fast DDS shared-memory segments mapped (None: cannot tell)."""
    try:
        with open(maps) as f:
            return any(p in line for line in f for p in SHM_PREFIXES)
    except OSError:
        return None


def in_use(asked: str | None, info: Callable[[str], None]) -> str:
    """What the middleware uses, as this process finds it (``transports`` on /diagnostics), and
    one ``info`` line when UDP was asked for and shared memory is used anyway."""
    shm = shared_memory_in_use()
    if shm is None:
        return "unknown (no /proc/self/maps)"
    if not shm:
        return f"UDP (no shared memory){f': asked for {asked}' if asked else ''}"
    if asked is not None:
        info(f"Fast DDS uses shared memory although this node asked for {asked} only: a peer"
             " process that is stopped can then hold this node's publishing for about 1 s"
             " (docs/ros.md, 'What held the bridge')")
    return "shared memory and UDP"
