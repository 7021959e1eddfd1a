"""The pipeline's message protocol and node settings (no rclpy needed)."""

from __future__ import annotations

import json
import math

import pytest

from feast_rl_ros.config import load_preset
from feast_rl_ros.core.params import ParamError
from feast_rl_ros.nodes import protocol as P
from feast_rl_ros.settings.nodes import BridgeSettings


def test_observation_round_trip_and_checks():
    data = P.encode_observation(5, (3, 7), False, True, [0.5, -1.0])
    ob = P.decode_observation(data, 2, 5)
    assert ob.key == (3, 7) and ob.truncated and not ob.terminated and ob.x == [0.5, -1.0]
    assert ob.ended and ob.run == 5
    with pytest.raises(P.ProtocolError, match="7 values, expected 8"):
        P.decode_observation(data, 3, 5)
    with pytest.raises(P.ProtocolError, match="NaN"):
        P.decode_observation(P.encode_observation(5, (0, 0), False, False, [math.nan]), 1, 5)
    with pytest.raises(P.ProtocolError, match="integers"):
        P.decode_observation([5, 0.5, 0, 0, 0, 1.0], 1, 5)
    with pytest.raises(P.ProtocolError, match="'terminated' must be 0 or 1"):
        P.decode_observation([5, 0, 0, 2, 0, 1.0], 1, 5)
    with pytest.raises(P.ProtocolError, match=r"integers in \[0, 1000000000\)"):
        P.decode_observation([5, 1e15, 0, 0, 0, 1.0], 1, 5)  # bounded keys


def test_only_the_run_s_own_messages_are_taken():
    data = P.encode_observation(5, (0, 0), False, False, [0.0])
    with pytest.raises(P.ForeignRun, match="message of run 5, this node follows run 6"):
        P.decode_observation(data, 1, 6)
    assert P.decode_observation(data, 1, None).run == 5  # no run yet: any
    with pytest.raises(P.ProtocolError, match="run id 0 is not an integer"):
        P.decode_td([0, 0, 0, 0.5], None)
    with pytest.raises(P.ForeignRun):
        P.decode_spike([8, 1, 2, 3], 10, 7)


def test_env_info_is_checked():
    ok = P.decode_env_info(json.dumps({"run": 3, "obs_dim": 2, "n_actions": [2],
                                       "obs_low": [0, 0], "obs_high": [1, 1]}))
    assert ok.run == 3 and ok.obs_low == [0.0, 0.0]
    for doc, match in [
        ("not json", "not JSON"), ("[1, 2]", "expected a JSON object"),
        (json.dumps({"obs_dim": 2, "n_actions": [2]}), "'run' must be an integer"),
        (json.dumps({"run": 3, "n_actions": [2]}), "'obs_dim' must be an integer"),
        (json.dumps({"run": 3, "obs_dim": 2, "n_actions": [10**9]}), "'n_actions' must be"),
        (json.dumps({"run": 3, "obs_dim": 2, "n_actions": []}), "'n_actions' must be"),
        (json.dumps({"run": 3, "obs_dim": 2, "n_actions": [2], "obs_low": [0, 0]}),
         "come together"),
        (json.dumps({"run": 3, "obs_dim": 2, "n_actions": [2], "obs_low": [0], "obs_high": [1]}),
         "must be 2 finite numbers"),
        ("[" * 100000, "not JSON"),
    ]:
        with pytest.raises(P.ProtocolError, match=match):
            P.decode_env_info(doc)
    assert P.decode_stage_info(json.dumps({"run": 3, "n_hidden": 10}), "x") == (3, 10)
    with pytest.raises(P.ProtocolError, match="'n_hidden'"):
        P.decode_stage_info(json.dumps({"run": 3, "n_hidden": -1}), "x")


def test_spike_action_td_checks():
    assert P.decode_spike([1, 1, 2, 99], 100, 1) == ((1, 2), 99)
    with pytest.raises(P.ProtocolError, match="outside the hidden layer"):
        P.decode_spike([1, 1, 2, 100], 100, 1)
    assert P.decode_action([1, 0, 4, 1, 2], [2, 3], 1) == ((0, 4), [1, 2])
    with pytest.raises(P.ProtocolError, match="group 1 outside"):
        P.decode_action([1, 0, 4, 1, 3], [2, 3], 1)
    with pytest.raises(P.ProtocolError, match="4 values, expected 5"):
        P.decode_action([1, 0, 4, 1], [2, 3], 1)
    assert P.decode_td([1, 2, 5, -0.25], 1) == ((2, 5), -0.25)
    with pytest.raises(P.ProtocolError):
        P.decode_td([1, 2, 5, math.inf], 1)
    r = P.decode_reward(P.encode_reward(1, (1, 0), 0.0, False, False), 1)
    assert r.key == (1, 0) and not r.ended


def test_sequencer():
    s = P.Sequencer()
    assert s.classify((4, 2)) == "next"  # anything starts a stream
    s.advance((4, 2), False)
    assert s.expected == (4, 3)
    assert s.classify((4, 3)) == "next"
    assert s.classify((4, 2)) == "last"
    assert s.classify((4, 1)) == "old"
    assert s.classify((4, 6)) == "ahead" and s.skipped((4, 6)) == 3
    s.advance((4, 3), True)
    assert s.expected == (5, 0)
    assert s.classify((5, 0)) == "next"
    assert s.classify((5, 1)) == "ahead" and s.skipped((5, 1)) == 1
    s.advance((5, 1), False)
    # across an episode end: the new episode's earlier steps plus at least the old one's end
    assert s.skipped((6, 3)) == 4


def test_bridge_settings_validation():
    BridgeSettings().validate()
    with pytest.raises(ParamError, match="needs timing 'free_running'"):
        BridgeSettings(source="topics").validate()
    with pytest.raises(ParamError, match="observation_topics"):
        BridgeSettings(source="topics", timing="free_running").validate()
    s = BridgeSettings(source="topics", timing="free_running",
                       observation_topics="[{topic: js, adapter: joint_state, joints: [a]}]",
                       reward_topic="r", action_topic="cmd", action_adapter="{adapter: int32, n_actions: 2}")
    s.validate()
    assert s.observation_specs()[0]["joints"] == ["a"]
    assert s.action_spec() == {"adapter": "int32", "n_actions": 2}


def test_presets_accept_node_settings(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text("/**:\n  ros__parameters:\n    timing: free_running\n"
                 "/**/env_bridge:\n  ros__parameters:\n    rate_hz: 20.0\n")
    p = load_preset(f)
    assert p.extra["env_bridge"][0].timing == "free_running"
    assert p.extra["clustering"][0].timing == "free_running"
    assert p.extra["env_bridge"][0].rate_hz == 20.0


def test_far_ahead_is_beyond_what_a_buffer_holds():
    """A peer's step beyond the buffer (lock-step) means the receiver lost track: it resyncs."""
    s = P.Sequencer()
    assert not s.far_ahead((10**6, 0))  # nothing taken yet: anything starts
    s.advance((3, 5), False)
    assert not s.far_ahead((3, 5 + P.MAX_BUFFER)) and not s.far_ahead((4, P.MAX_BUFFER - 1))
    for key in ((3, 6 + P.MAX_BUFFER), (5, 0), (10**6, 1)):
        assert s.far_ahead(key), key
    assert not s.far_ahead((3, 2))  # older ones are stale, not ahead
    s.resync()
    assert s.classify((9, 9)) == "next" and s.expected is None


def test_skip_spikes_decode_and_nothing_below():
    assert P.decode_spike([7, 0, 3, P.SKIP], 10, 7) == ((0, 3), P.SKIP)
    with pytest.raises(P.ProtocolError, match="outside the hidden layer"):
        P.decode_spike([7, 0, 3, -2], 10, 7)


def test_protocol_errors_name_their_kind():
    with pytest.raises(P.ProtocolError) as e:
        P.decode_reward([7, 0, 0, 1.0, 0, 0, 5], 7)
    assert e.value.kind == "length"
    with pytest.raises(P.ForeignRun) as e:
        P.decode_reward([8, 0, 0, 1.0, 0, 0], 7)
    assert e.value.kind == "another run"
