"""The Fast DDS transports a node asks for (nodes/transport.py): UDP unless the user chose, the
same under LOCALHOST by a profile of rmw_fastrtps's LOCALHOST discovery on UDPv4, and what is in
use read from the process itself."""
from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

from feast_rl_ros.nodes import transport


def test_udp_unless_the_user_chose():
    assert transport.plan({}) == "udp"
    assert transport.plan({"RMW_IMPLEMENTATION": "rmw_fastrtps_cpp"}) == "udp"
    assert transport.plan({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}) == "localhost"
    assert transport.plan({"FASTDDS_BUILTIN_TRANSPORTS": "DEFAULT"}) is None
    assert transport.plan({"FASTDDS_DEFAULT_PROFILES_FILE": "/etc/dds.xml",
                           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}) is None
    assert transport.plan({"FASTRTPS_DEFAULT_PROFILES_FILE": "/etc/dds.xml"}) is None
    assert transport.plan({"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}) is None


def test_prepare_sets_the_environment_and_writes_the_localhost_profile(monkeypatch):
    monkeypatch.setattr(transport.socket, "getaddrinfo", _resolve)
    env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_STATIC_PEERS": "10.0.0.7; localhost;"}
    asked, path = transport.prepare(env)
    try:
        assert asked == "UDPv4, LOCALHOST discovery"
        assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT"
        assert env[transport.profile_variable(env)] == path
        text = Path(path).read_text()
        assert "<type>SHM</type>" not in text and "<type>UDPv4</type>" in text
        peers = [line.strip() for line in text.splitlines() if "<address>" in line]
        assert peers == [f"<locator><udpv4><address>{a}</address></udpv4></locator>"
                         for a in ("127.0.0.1", "10.0.0.7")]  # localhost: 127.0.0.1
    finally:
        os.unlink(path)
    env = {}
    assert transport.prepare(env) == ("UDPv4", None) and env == {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}
    env = {"FASTDDS_BUILTIN_TRANSPORTS": "DEFAULT"}
    assert transport.prepare(env) == (None, None) and env == {"FASTDDS_BUILTIN_TRANSPORTS": "DEFAULT"}


def test_the_profiles_variable_follows_the_fast_dds_version():
    assert transport.profile_variable({"ROS_DISTRO": "jazzy"}) == "FASTRTPS_DEFAULT_PROFILES_FILE"
    assert transport.profile_variable({"ROS_DISTRO": "kilted"}) == "FASTDDS_DEFAULT_PROFILES_FILE"
    assert transport.profile_variable({"ROS_DISTRO": "rolling"}) == "FASTDDS_DEFAULT_PROFILES_FILE"


def test_rcl_s_reading_of_the_range_and_the_user_s_files(tmp_path, monkeypatch):
    assert transport.plan({"ROS_AUTOMATIC_DISCOVERY_RANGE": "localhost"}) == "localhost"  # unknown
    assert transport.plan({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}) == "udp"
    assert transport.plan({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT"}) == "udp"
    assert transport.plan({"ROS_AUTOMATIC_DISCOVERY_RANGE": ""}) == "udp"
    monkeypatch.chdir(tmp_path)
    (tmp_path / "DEFAULT_FASTDDS_PROFILES.xml").write_text("<dds/>")
    assert transport.plan({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}) is None
    assert transport.plan({"SKIP_DEFAULT_XML_FILE": "1"}) == "udp"


def _resolve(name, port, family):  # no name service in a unit test
    if name == "localhost":
        return [(family, 2, 17, "", ("127.0.0.1", 0))]
    raise socket.gaierror(-2, "Name or service not known")


def test_a_static_peer_without_an_ipv4_address_leaves_localhost_to_rmw(monkeypatch):
    monkeypatch.setattr(transport.socket, "getaddrinfo", _resolve)
    assert transport.ipv4("10.0.0.7") == "10.0.0.7" and transport.ipv4("localhost") == "127.0.0.1"
    assert transport.ipv4("::1") is None and transport.ipv4("no-such-host.invalid") is None
    env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_STATIC_PEERS": "10.0.0.7;::1"}
    assert transport.prepare(env) == (None, None)
    assert env == {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_STATIC_PEERS": "10.0.0.7;::1"}


def test_the_deprecated_localhost_only_counts_where_rcl_still_reads_it():
    old = {"ROS_LOCALHOST_ONLY": "1", "ROS_DISTRO": "jazzy"}
    assert transport.plan(old) == "localhost"
    assert transport.plan({"ROS_LOCALHOST_ONLY": "1", "ROS_DISTRO": "kilted"}) == "udp"
    old["ROS_STATIC_PEERS"] = "10.0.0.7"  # dropped by Jazzy's rcl under ROS_LOCALHOST_ONLY
    _, path = transport.prepare(old)
    assert "10.0.0.7" not in Path(path).read_text()
    os.unlink(path)
    assert "ROS_LOCALHOST_ONLY" not in old and old["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT"


def test_shared_memory_is_read_from_the_maps(tmp_path):
    maps = tmp_path / "maps"
    for name, shm in (("/dev/shm/fastdds_port7000", True), ("/dev/shm/fastrtps_port7000", True),
                      ("/usr/lib/libc.so.6", False)):
        maps.write_text(f"7f00-7f10 rw-s 00000000 00:19 12 {name}\n")
        assert transport.shared_memory_in_use(str(maps)) is shm, name
    assert transport.shared_memory_in_use(str(tmp_path / "none")) is None


def test_a_process_with_the_localhost_profile_maps_no_shared_memory(tmp_path):
    """A real middleware: with the LOCALHOST profile, no shared memory."""
    code = ("import os, rclpy; from feast_rl_ros.nodes import transport;"
            " asked, path = transport.prepare(os.environ); rclpy.init();"
            " n = rclpy.create_node('t'); os.unlink(path);"
            " print(transport.in_use(asked, print)); n.destroy_node(); rclpy.shutdown()")
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
           "ROS_DOMAIN_ID": str(150 + os.getpid() % 50), "ROS_LOG_DIR": str(tmp_path)}
    for var in ("FASTDDS_BUILTIN_TRANSPORTS", *transport.PROFILE_VARS):
        env.pop(var, None)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == \
        "UDP (no shared memory): asked for UDPv4, LOCALHOST discovery"


def test_a_process_asking_for_udp_maps_no_shared_memory(tmp_path):
    """The default outside LOCALHOST: UDPv4 only, no shared memory mapped."""
    code = ("import os, rclpy; from feast_rl_ros.nodes import transport;"
            " asked, path = transport.prepare(os.environ); rclpy.init();"
            " n = rclpy.create_node('t');"
            " print(transport.in_use(asked, print)); n.destroy_node(); rclpy.shutdown()")
    env = {**os.environ, "ROS_DOMAIN_ID": str(150 + os.getpid() % 50), "ROS_LOG_DIR": str(tmp_path)}
    for var in ("FASTDDS_BUILTIN_TRANSPORTS", "ROS_AUTOMATIC_DISCOVERY_RANGE", *transport.PROFILE_VARS):
        env.pop(var, None)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == "UDP (no shared memory): asked for UDPv4"
