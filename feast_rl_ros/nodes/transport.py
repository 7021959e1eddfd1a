"""Which Fast DDS transports a node process asks for, and what it finds it uses.

Fast DDS's shared-memory transport shares locks between processes: a peer stopped while it holds
one (SIGSTOP, a debugger, a swapped-out process) held the bridge's ``publish()`` for up to ~1 s
with Python's GIL held, so neither its watchdog timer nor any thread of it could send the robot
the neutral command (``bench/tools/pause_stress.py``: 3 and 11 holds in 60 pauses with shared
memory, 0 over UDP; docs/ros.md, "What held the bridge").  So a node asks for UDPv4 only:

* by default ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``;
* under ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` rmw_fastrtps puts shared memory back
  whatever that variable or a profiles file says, so the node gets what rmw_fastrtps builds for
  LOCALHOST (no multicast; discovery by unicast to 127.0.0.1 over 32 participant ports, and to
  ``ROS_STATIC_PEERS``) as a Fast DDS profile of UDPv4 alone (:func:`localhost_profile`), with
  the range set to ``SYSTEM_DEFAULT`` so that rmw_fastrtps leaves the profile as it is.  Such a
  node and any other LOCALHOST process (``ros2 topic echo``, a robot driver) find each other
  the same way, and talk over UDP.

The user's own choice stands: ``FASTDDS_BUILTIN_TRANSPORTS`` given (``DEFAULT`` brings shared
memory back), a profiles file (``FASTDDS_DEFAULT_PROFILES_FILE``, or
``DEFAULT_FASTDDS_PROFILES.xml`` in the working directory), another middleware.  A static peer
with no IPv4 address leaves LOCALHOST to rmw_fastrtps, which refuses it with its own message.
"""

from __future__ import annotations

import ipaddress
import os
import socket
import tempfile
from collections.abc import Callable, MutableMapping
from importlib import metadata

SHM_PREFIXES = ("/dev/shm/fastdds_", "/dev/shm/fastrtps_")  # Fast DDS 3 (Kilted), 2.x (Jazzy)
PROFILE_VARS = ("FASTDDS_DEFAULT_PROFILES_FILE", "FASTRTPS_DEFAULT_PROFILES_FILE")
LOCALHOST_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>feast_rl_ros_udp</transport_id>
        <type>UDPv4</type>
        <maxInitialPeersRange>32</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="feast_rl_ros_localhost" is_default_profile="true">
      <rtps>
        <userTransports><transport_id>feast_rl_ros_udp</transport_id></userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <metatrafficUnicastLocatorList><locator><udpv4/></locator></metatrafficUnicastLocatorList>
          <initialPeersList>
{peers}
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
"""
"""What rmw_fastrtps sets for LOCALHOST (no multicast: a unicast metatraffic locator given;
127.0.0.1 and the static peers as initial peers, every participant port up to 32), with UDPv4
as the one transport instead of shared memory and UDPv4."""

def ipv4(peer: str) -> str | None:
    """A static peer as rmw_fastrtps takes it: an IPv4 address, or the first IPv4 address its
    name resolves to; None when there is none (rmw_fastrtps then refuses to start the node)."""
    try:
        return str(ipaddress.IPv4Address(peer))
    except ValueError:
        pass
    try:
        return socket.getaddrinfo(peer, None, socket.AF_INET)[0][4][0]
    except (OSError, UnicodeError, IndexError):
        return None


def localhost_profile(static_peers: str = "") -> str | None:
    """:data:`LOCALHOST_PROFILE` with 127.0.0.1 and each address of ``ROS_STATIC_PEERS``
    (``;``-separated, as rmw reads it) as initial peers; None if a peer has no IPv4 address (a
    profile Fast DDS cannot read would leave the node on its defaults: multicast, the network)."""
    peers = ["127.0.0.1"]
    for peer in (p.strip() for p in static_peers.split(";") if p.strip()):
        address = ipv4(peer)
        if address is None:
            return None
        peers.append(address)
    return LOCALHOST_PROFILE.replace("{peers}", "\n".join(
        f"            <locator><udpv4><address>{p}</address></udpv4></locator>"
        for p in dict.fromkeys(peers)))


def older_fast_dds(environ: MutableMapping[str, str]) -> bool:
    """Whether this ROS has Fast DDS 2 (Jazzy and older), told by ``ROS_DISTRO`` (a ROS install)
    or by the Jazzy wheels installed."""
    distro = environ.get("ROS_DISTRO", "").lower()
    if not distro:
        try:
            metadata.version("ros-jazzy-rclpy")
            distro = "jazzy"
        except metadata.PackageNotFoundError:
            pass
    return distro in ("humble", "iron", "jazzy")


def profile_variable(environ: MutableMapping[str, str]) -> str:
    """The variable naming a profiles file: Fast DDS 3 (Kilted on) reads the first of
    :data:`PROFILE_VARS`, Fast DDS 2 only the second (Kilted's rmw_fastrtps warns that it is
    deprecated)."""
    return PROFILE_VARS[1] if older_fast_dds(environ) else PROFILE_VARS[0]


RANGES = ("OFF", "LOCALHOST", "SUBNET", "SYSTEM_DEFAULT")
"""The values of ``ROS_AUTOMATIC_DISCOVERY_RANGE`` rcl knows; any other (set) value is LOCALHOST."""
DEFAULT_PROFILE_FILES = ("DEFAULT_FASTDDS_PROFILES.xml", "DEFAULT_FASTRTPS_PROFILES.xml")
"""Profiles Fast DDS reads from the working directory (3, 2) unless ``SKIP_DEFAULT_XML_FILE=1``."""


def localhost_only(environ: MutableMapping[str, str]) -> bool:
    """The deprecated ``ROS_LOCALHOST_ONLY`` (a value starting with 1), which Jazzy's rcl honours
    over the range and its static peers; Kilted's rcl no longer reads it."""
    return environ.get("ROS_LOCALHOST_ONLY", "").startswith("1") and older_fast_dds(environ)


def localhost(environ: MutableMapping[str, str]) -> bool:
    """Whether rcl keeps discovery to this machine: ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``
    (or a value rcl does not know, which it takes as LOCALHOST), or :func:`localhost_only`."""
    value = environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "")
    return value == "LOCALHOST" or (value != "" and value not in RANGES) or localhost_only(environ)


def user_profile(environ: MutableMapping[str, str], cwd: str = ".") -> bool:
    """Whether the user gave Fast DDS a profiles file: by variable, or in the working directory."""
    if any(environ.get(var) for var in PROFILE_VARS):
        return True
    return environ.get("SKIP_DEFAULT_XML_FILE") != "1" and any(
        os.path.exists(os.path.join(cwd, name)) for name in DEFAULT_PROFILE_FILES)


def plan(environ: MutableMapping[str, str]) -> str | None:
    """What to ask for: ``"udp"``, ``"localhost"`` (:data:`LOCALHOST_PROFILE`; shared memory
    under LOCALHOST held the bridge's ``publish()`` up to 2.7 s, ``bench/tools/pause_stress.py``)
    or None (the user chose)."""
    rmw = environ.get("RMW_IMPLEMENTATION", "") or "rmw_fastrtps_cpp"
    if not rmw.startswith("rmw_fastrtps") or environ.get("FASTDDS_BUILTIN_TRANSPORTS"):
        return None
    if user_profile(environ):
        return None
    if localhost(environ):
        return "localhost"
    return "udp"


def prepare(environ: MutableMapping[str, str] = os.environ) -> tuple[str | None, str | None]:
    """Before ``rclpy.init``: set ``environ`` as :func:`plan` says.  Returns (what was asked,
    the profile file written, which the caller removes once its node exists)."""
    kind = plan(environ)
    if kind == "udp":
        environ["FASTDDS_BUILTIN_TRANSPORTS"] = "UDPv4"
        return "UDPv4", None
    if kind == "localhost":
        profile = localhost_profile("" if localhost_only(environ)  # rcl drops the peers then
                                    else environ.get("ROS_STATIC_PEERS", ""))
        if profile is None:
            return None, None  # rmw_fastrtps says which peer it cannot resolve
        fd, path = tempfile.mkstemp(prefix="feast_rl_ros_dds_", suffix=".xml")
        with os.fdopen(fd, "w") as f:
            f.write(profile)
        environ[profile_variable(environ)] = path
        environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SYSTEM_DEFAULT"
        environ.pop("ROS_LOCALHOST_ONLY", None)  # on Jazzy it would win over the range
        return "UDPv4, LOCALHOST discovery", path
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
