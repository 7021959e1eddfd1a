"""Load smoke test: ``bench/bench_load.py`` for 5 s at 1 kHz (free-running, a fake sensor on a
robot's topics, the three nodes as processes; diagnostics every 0.25 s so that the bench's opening,
closing and drain are short), so the bench and the accounting it checks run in CI.

What is checked (the bench's JSON), exactly where the nodes' counters allow it.  The
step-by-step accounting needs the bench's own subscriptions to ``spikes`` and ``td_error`` to
have every message; on a machine busy with other jobs they can fall behind, and then only the
nodes' side is checked (alive, exit 0, finite TD errors, env_bridge's exact count, memory) and a
warning says so:

* every node is alive until the bench stops it and exits 0 on SIGINT; every /diagnostics status
  has a valid ``level`` (one byte, 0..3); clustering and actor_critic were ready at level OK;
* TD errors arrived, all decodable and finite, one per actor_critic step, each episode's first
  one 0 (no bootstrap across an episode boundary); the bench got one spike per clustering step;
* env_bridge: ``steps + lost + rejected + unobserved_before_first == sent`` (``lost``: gaps in the
  sensor's publication sequence numbers; the bench's paced opening messages, those env_bridge
  never got counted ``unobserved_before_first``, and its closing messages, sent until env_bridge
  accounted for all, leave no message outside a gap);
* clustering and actor_critic: ``dropped`` is exactly the sequencer's rule applied to the steps
  each took (read off its spikes / TD errors): the gap inside an episode, across an episode end the
  new episode's skipped steps + 1; so ``env steps - steps - dropped`` is exactly the old episodes'
  last steps that rule leaves out (``undercount``, 0 when no end was skipped by more than one
  step), never negative.  clustering's ``td_missed`` is not part of it; it must be at least
  the clustered steps (episode ends aside) that got no TD error (a bench error otherwise);
* episodes: actor_critic's count is its learned episode ends plus ``ends_not_learned``, and
  ``ends_not_learned`` is the ends its TD stream jumps over; clustering's is the ends it clustered
  plus those it jumped over; env_bridge's minus each node's is what the node's first and last
  steps predict (0: the opening's step in episode 0 and the closing's step pass all three);
* memory: each node's RSS grows less than 16 MiB over the 5 s window (loose: the bench's own 60 s
  run checks flatness).
"""

from __future__ import annotations

import importlib.util
import json
import warnings

import pytest

pytest.importorskip("rclpy")

from test.rosutil import ROOT, domain_id

pytestmark = pytest.mark.ros

NODES = ("env_bridge", "clustering", "actor_critic")


def _bench():
    spec = importlib.util.spec_from_file_location("bench_load", ROOT / "bench" / "bench_load.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_load_smoke_1khz(tmp_path):
    out = tmp_path / "load.json"
    code = _bench().main(["--duration", "5", "--warmup", "1", "--rate", "1000", "--out", str(out),
                          "--diag-period", "0.25", "--domain", str(domain_id()),
                          "--log-dir", str(tmp_path / "logs"), "--quiet",
                          "--max-rss-growth", "16", "--max-rss-slope", "100000"])
    r = json.loads(out.read_text())
    assert not r["errors"], (r["errors"], r.get("traceback"))
    nodes = r["nodes"]
    for n in NODES:
        assert nodes[n]["alive_until_stop"] and nodes[n]["exit_code"] == 0, (n, nodes[n].get("log_tail"))
        assert nodes[n]["diagnostics_received"] > 0 and not nodes[n]["invalid_levels"], (n, nodes[n])
        assert set(nodes[n]["levels"]) <= {"0", "1", "2", "3"}, (n, nodes[n]["levels"])
    ph = r["phases"]
    assert ph["closing"]["all_accounted"], ph

    td = r["td"]
    assert td["received"] > 100, td
    assert td["nonfinite"] == 0 and td["undecodable"] == 0, td
    assert td["new_episodes"] > 0 and td["new_episode_nonzero"] == 0, td

    f = {n: nodes[n]["final"] for n in NODES}
    a = r["accounting"]
    e = a["env_bridge"]
    assert r["sensor"]["sent_total"] == e["sent"] > 0
    assert e["rejected"] == 0 and e["residual"] == 0 and e["exact"], e
    # every message a step, lost, or sent before a reset was done (in flight when the episode
    # ended: not the next episode's start)
    assert e["steps"] + e["lost"] + e["reset_wait"] + e["unobserved_before_first"] == e["sent"], e
    for n in NODES:
        assert nodes[n]["rss_mib"]["growth"] < 16.0, (n, nodes[n]["rss_mib"])
    if not (ph["drain"]["settled"] and a["clustering"]["stream_complete"]
            and a["actor_critic"]["stream_complete"]):
        # the bench's own reader fell behind (a busy machine: its spikes / TD subscriptions lost
        # messages), so the step-by-step accounting below cannot be made; the nodes' side was
        # checked above
        warnings.warn(f"load smoke: the bench missed messages, accounting not checked: {ph}",
                      stacklevel=1)
        return
    env_steps = f["env_bridge"]["steps"]
    for n in ("clustering", "actor_critic"):
        d, s = a[n], a[n]["stream"]
        assert d["received_by_bench"] == f[n]["steps"] == s["steps"] and s["out_of_order"] == 0, (n, d)
        assert s["first"][0] == 0 and s["after_last"] == 0, (n, s)
        assert f[n]["dropped"] == s["dropped_by_rule"], (n, d)
        assert f[n]["steps"] + s["skipped"] == env_steps, (n, d)
        assert env_steps - f[n]["steps"] - f[n]["dropped"] == s["undercount"] >= 0, (n, d)
    ac, cl = a["actor_critic"], a["clustering"]
    assert f["actor_critic"]["episodes"] == ac["ends_taken"] + f["actor_critic"]["ends_not_learned"], ac
    assert f["actor_critic"]["ends_not_learned"] == ac["ends_jumped"], ac
    assert f["clustering"]["episodes"] == cl["ends_taken"] + cl["ends_jumped"], cl
    ep = a["episodes"]
    assert ep["env_bridge"] >= 2, ep  # up to 1 kHz for 6 s in episodes of 501 steps
    assert ep["env_bridge_minus_clustering"] == ep["expected_env_bridge_minus_clustering"] == 0, ep
    assert ep["env_bridge_minus_actor_critic"] == ep["expected_env_bridge_minus_actor_critic"] == 0, ep
    assert code == 0 and r["ok"], r["checks"]
