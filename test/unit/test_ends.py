"""Episode-end conditions and the neutral command (msg_adapters/ends.py), without a graph."""

import numpy as np
import pytest

import msg_adapters as ma
from msg_adapters.ends import ObservationLimits, RewardCondition, end_kind, neutral_command


@pytest.mark.parametrize("text, hits, misses", [
    ("== 0", [0.0, -0.0, 1e-12], [1.0, -1.0]),
    ("<= -1", [-1.0, -5.0], [0.0, -0.5]),
    (">= 10", [10.0, 11.0], [9.99]),
    ("< 0.5", [0.0], [0.5]),
    ("> 1e3", [1001.0], [1000.0]),
])
def test_reward_conditions(text, hits, misses):
    c = RewardCondition.parse(text)
    assert all(c(r) for r in hits) and not any(c(r) for r in misses)


@pytest.mark.parametrize("bad", ["0", "= 0", "== zero", "~ 1", ""])
def test_bad_reward_conditions_say_how(bad):
    with pytest.raises(ma.AdapterError, match="operator and a number"):
        RewardCondition.parse(bad)


def test_observation_limits_by_name_or_index():
    names = ["/joint_states:cart.position", "/joint_states:pole_hinge.position"]
    lim = ObservationLimits([{"dim": "pole_hinge.position", "low": -0.2, "high": 0.2},
                             {"dim": 0, "high": 2.4}], names, 2)
    assert lim(np.array([0.0, 0.1])) is None
    assert lim(np.array([0.0, 0.3])) == "/joint_states:pole_hinge.position = 0.3 > 0.2"
    assert lim(np.array([2.5, 0.0])) == "/joint_states:cart.position = 2.5 > 2.4"
    assert "outside" in str(lim)
    for spec, match in [([{"dim": "elbow"}], "no observation dimension 'elbow'"),
                        ([{"dim": 5}], "not a name or an index"),
                        ([{"dim": 0, "low": 1, "high": 0}], "must be below"),
                        ([{"dim": 0, "lo": 1}], "must be a mapping"), ([], "must be a list")]:
        with pytest.raises(ma.AdapterError, match=match):
            ObservationLimits(spec, names, 2)
    two = ["/a:x.position", "/b:x.position"]
    with pytest.raises(ma.AdapterError, match="more than one"):
        ObservationLimits([{"dim": "x.position"}], two, 2)


def test_end_kinds():
    assert end_kind("terminated") == "terminated" and end_kind("truncated") == "truncated"
    with pytest.raises(ma.AdapterError):
        end_kind("done")


def test_neutral_commands():
    pytest.importorskip("geometry_msgs")
    table = ma.build_action_adapter("twist_table", table=[[1.0], [-1.0]], fields=["linear.x"])
    zero = neutral_command("", table)  # a Twist table: a zero Twist by default
    assert zero.linear.x == 0.0 and zero.angular.z == 0.0
    assert neutral_command([1], table).linear.x == -1.0
    assert neutral_command({"angular.z": 0.5}, table).angular.z == 0.5
    assert neutral_command("none", table) is None
    pytest.importorskip("std_msgs")
    ints = ma.build_action_adapter("int32", n_actions=3)
    assert neutral_command("", ints) is None  # 0 may be a real action: only when asked
    assert neutral_command([1], ints).data == 1 and neutral_command("zero", ints).data == 0
    assert neutral_command({"data": 2}, ints).data == 2
    with pytest.raises(ma.AdapterError, match="no field"):
        neutral_command({"speed": 1}, ints)
    with pytest.raises(ma.AdapterError):
        neutral_command([3], ints)  # outside the action group


def test_inbox_gives_each_signal_to_the_step_it_was_sent_with():
    """After a stall the executor may take an "episode over" sent after the final state before
    the states queued ahead of it: it still ends the episode at the state sent after it."""
    from msg_adapters.ends import StepInbox

    inbox = StepInbox()
    inbox.add(10, 1.0)                          # reward, sent with the state of 11
    inbox.add(20, 1.0)                          # ... with the state of 21
    inbox.add(25, 0.0, (False, "episode_done"))  # the event, after the state of 21
    assert inbox.take(11) == (1.0, None)
    assert inbox.take(21) == (1.0, None)        # handled late, the event stays for the next
    assert inbox.take(31) == (0.0, (False, "episode_done"))
    inbox.add(40, 0.0, (False, "time limit"))
    inbox.add(39, 0.0, (True, "reward == 0"))
    assert inbox.take(41)[1] == (True, "reward == 0")  # terminated wins over truncated
    inbox.add(50, 1.0)
    inbox.start(45)                             # kept: sent after the new episode's start
    assert not inbox.add(44, 1.0)               # refused: the episode before's
    assert len(inbox) == 1 and inbox.take(60) == (1.0, None)
    small = StepInbox(capacity=3)
    for t in range(10):
        small.add(t, 1.0)
    assert small.take(100) == (3.0, None)       # the newest three
    assert small.dropped == 7                   # the others counted, not lost in silence


def test_inbox_counts_the_robot_episodes_none_of_whose_states_arrived():
    """A busy bridge loses a whole short episode's states from its best-effort queue: the ends
    of that episode and of the next one (sent 30 ns apart, a state period of 10) are taken by
    one state, one episode of the robot's is merged, and counted; one episode's own ends sent
    together, and a late copy of an end taken before, are not."""
    from msg_adapters.ends import StepInbox

    inbox = StepInbox()
    inbox.add(50, 0.0, (True, "reward == 0"))      # before the first episode: not ours
    inbox.start(60)
    inbox.add(100, 0.0, (True, "reward == 0"))
    inbox.add(101, 0.0, (False, "episode_done"))   # the same episode's, in the same tick
    assert inbox.take(105, apart_ns=5)[1] == (True, "reward == 0") and inbox.merged == 0
    inbox.start(110)
    assert not inbox.add(102, 0.0, (False, "episode_done"))  # a late copy of the end taken
    inbox.add(140, 0.0, (True, "reward == 0"))     # an episode of which nothing arrived ...
    inbox.add(170, 0.0, (True, "reward == 0"))     # ... and the one that was going on
    assert inbox.take(175, apart_ns=5)[1] is not None and inbox.merged == 1
    inbox.start(180)
    inbox.add(200, 0.0, (True, "reward == 0"))     # an episode of which nothing arrived, its
    inbox.start(215)                               # end heard only after the next one began:
    inbox.add(230, 0.0, (True, "reward == 0"))     # refused by the episode, judged all the same
    assert inbox.take(235, apart_ns=5)[1] is not None and inbox.merged == 2
    inbox.add(260, 0.0, (True, "reward == 0"))
    inbox.add(290, 0.0, (True, "reward == 0"))
    assert inbox.take(295)[1] is not None and inbox.merged == 2  # no period known: not judged


def test_repeated_ends_and_the_bridge_s_own_ends_are_no_merged_episodes():
    """A robot that repeats its end every tick while it waits for its reset (a Bool terminal
    topic that stays true) loses no state: however many ends, none is a merged episode; and the
    robot's end of an episode the bridge ended itself (its step limit) is that episode's."""
    from msg_adapters.ends import StepInbox

    inbox = StepInbox()
    inbox.start(0)
    inbox.add(100, 0.0, (True, "/fallen is true"))
    assert inbox.take(105, apart_ns=5, lost=0)[1] is not None
    for t in range(110, 200, 10):                  # waiting for the reset: the end again and again
        inbox.add(t, 0.0, (True, "/fallen is true"))
    inbox.start(205)                               # the reset done: the next start state
    inbox.add(300, 0.0, (True, "/fallen is true"))
    assert inbox.take(305, apart_ns=5, lost=0)[1] is not None and inbox.merged == 0
    inbox.start(310)
    inbox.ended(350)                               # the bridge's step limit, at the state of 350
    inbox.add(351, 0.0, (True, "/fallen is true"))  # the robot's own end of it, a moment later
    inbox.start(360)
    inbox.add(400, 0.0, (True, "/fallen is true"))
    assert inbox.take(405, apart_ns=5, lost=3)[1] is not None and inbox.merged == 0
    inbox.start(410)
    inbox.add(440, 0.0, (True, "/fallen is true"))  # lost: every state of this episode ...
    inbox.add(470, 0.0, (True, "/fallen is true"))
    assert inbox.take(475, apart_ns=5, lost=4)[1] is not None and inbox.merged == 1
