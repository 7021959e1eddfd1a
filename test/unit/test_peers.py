"""Peers are processes, not run ids: binding, restarts, conflicts (feast_rl_ros.nodes.peers)."""

from __future__ import annotations

from feast_rl_ros.nodes.peers import (
    GUID_PREFIX,
    Peers,
    instance_of,
    instance_of_doc,
    label_of,
    named,
    printable,
)

A, B, C = b"a" * GUID_PREFIX, b"b" * GUID_PREFIX, b"c" * GUID_PREFIX


def graph(*present: bytes):
    return lambda inst: inst in present


def test_instance_is_the_participant_prefix_of_the_publisher_gid():
    info = {"publisher_gid": {"data": A + b"\x00\x00\x13\x03"}}
    assert instance_of(info) == A
    assert instance_of({}) == b"" and instance_of(None) == b""
    assert instance_of({"publisher_gid": {"data": b"\x01\x02"}}) == b""


def test_the_first_set_up_message_binds_and_only_that_process_is_a_peer():
    p = Peers(timeout=5.0)
    assert p.check("env_bridge", A, 0.0, graph(A)) == "unbound"
    assert p.offer("env_bridge", A, "bridge A", 0.0, graph(A)).verdict == "bound"
    assert p.check("env_bridge", A, 1.0, graph(A)) == "peer"
    assert p.check("env_bridge", B, 1.0, graph(A, B)) == "foreign"  # no set-up message: a stranger
    assert p.check("env_bridge", b"", 1.0, graph(A)) == "foreign"
    assert p.offer("env_bridge", A, "bridge A again", 2.0, graph(A)).verdict == "same"


def test_a_second_live_process_is_a_conflict_and_is_never_followed():
    p = Peers(timeout=5.0)
    p.offer("env_bridge", A, "A", 0.0, graph(A))
    offer = p.offer("env_bridge", B, "B", 1.0, graph(A, B))
    assert offer.verdict == "conflict" and offer.old.instance == A
    assert p.conflicts() == []  # A has not sent since B came: maybe a restart, not yet a conflict
    assert p.check("env_bridge", A, 2.0, graph(A, B)) == "peer"
    assert [(r, b.instance, o.instance) for r, b, o in p.conflicts()] == [("env_bridge", A, B)]
    assert p.check("env_bridge", B, 3.0, graph(A, B)) == "candidate"
    # B stops: the conflict ends, A was followed all along
    assert p.review(3.5, lambda role: graph(A)) == []
    assert p.conflicts() == [] and p.instance("env_bridge") == A


def test_a_set_up_message_of_another_process_is_a_rival_only_while_the_bound_one_runs():
    """Its content is then not judged (a stranger's forged env_info must not make a learner ask
    to be restarted); from the bound process, or once that one has gone, it is."""
    p = Peers(timeout=5.0)
    assert not p.rival("env_bridge", B, 0.0, graph(A, B))     # nobody bound yet
    p.offer("env_bridge", A, "A", 0.0, graph(A))
    assert not p.rival("env_bridge", A, 1.0, graph(A, B))     # the bound one itself
    assert p.rival("env_bridge", B, 1.0, graph(A, B))         # A still runs
    assert not p.rival("env_bridge", B, 1.0, graph(B))        # A left the graph: a restart
    assert not p.rival("env_bridge", B, 6.0, graph(A, B))     # A silent for the timeout
    assert p.instance("env_bridge") == A                       # asking changes nothing


def test_a_restarted_process_replaces_one_gone_from_the_graph_at_once():
    p = Peers(timeout=5.0)
    p.offer("clustering", A, "A", 0.0, graph(A))
    offer = p.offer("clustering", B, "B", 1.0, graph(B))  # A left the graph (a clean exit)
    assert offer.verdict == "switched" and offer.old.instance == A
    assert p.check("clustering", B, 1.1, graph(B)) == "peer"
    assert p.check("clustering", A, 1.2, graph(B)) == "foreign"


def test_a_killed_process_still_on_the_graph_is_replaced_once_silent_for_the_timeout():
    p = Peers(timeout=5.0)
    p.offer("actor_critic", A, "A", 0.0, graph(A))
    p.check("actor_critic", A, 1.0, graph(A))            # A's last message, then SIGKILL
    assert p.offer("actor_critic", B, "B", 3.0, graph(A, B)).verdict == "conflict"
    assert p.conflicts() == []                             # A is silent: not a live second one
    assert p.check("actor_critic", B, 4.0, graph(A, B)) == "candidate"
    assert p.check("actor_critic", B, 6.5, graph(A, B)) == "switched"   # 5.5 s of silence
    assert p.instance("actor_critic") == B and not p.candidates
    # or promoted by a review, without a message from it
    q = Peers(timeout=5.0)
    q.offer("actor_critic", A, "A", 0.0, graph(A))
    q.offer("actor_critic", B, "B", 1.0, graph(A, B))
    assert q.review(4.0, lambda role: graph(A, B)) == []
    assert [(r, o.instance, n.instance) for r, o, n in q.review(6.0, lambda role: graph(A, B))] \
        == [("actor_critic", A, B)]


def test_where_no_sender_is_named_the_nonce_tells_processes_and_the_newest_is_followed():
    """Jazzy: a set-up message's process is its nonce; loop messages (no sender) are the bound
    peer's; a newer set-up message of the role replaces the bound one at once."""
    old, new = instance_of_doc({"nonce": 1}), instance_of_doc({"nonce": 2})
    assert old and old != new and not named(old) and named(A)
    assert instance_of_doc({"nonce": "1"}) == b"" and instance_of_doc({"nonce": True}) == b""
    assert instance_of_doc([1]) == b"" and instance_of_doc({}) == b""
    p = Peers(timeout=5.0)
    assert p.offer("env_bridge", old, "old", 0.0, graph()).verdict == "bound"
    assert p.check("env_bridge", b"", 1.0, graph()) == "peer"
    assert p.offer("env_bridge", old, "old again", 1.5, graph()).verdict == "same"
    offer = p.offer("env_bridge", new, "new", 2.0, graph())
    assert offer.verdict == "switched" and offer.old.instance == old
    assert p.check("env_bridge", b"", 2.1, graph()) == "peer" and p.instance("env_bridge") == new
    assert p.check("env_bridge", B, 2.2, graph(B)) == "foreign"  # a named sender is no peer of it


def test_labels_are_inert_text():
    doc = {"node": "/env_bridge\n[FATAL] forged\x1b[31m", "pid": 12, "host": "h" * 500, "run": 7}
    text = label_of(doc, "env_bridge")
    assert "\n" not in text and "\x1b" not in text and "\\n[FATAL]" in text and len(text) <= 80
    assert printable("a\tb\u202ec", 20) == "a\\tb\\u202ec"
    assert len(printable("x" * 1000, 50)) == 50
