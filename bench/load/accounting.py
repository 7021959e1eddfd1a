"""What ``bench/bench_load.py`` measures and checks: process readings, the steps each node took,
and the analysis of a run against the rules stated in that script's docstring."""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import subprocess
import time
from pathlib import Path
from typing import Any

NODES = ("env_bridge", "clustering", "actor_critic")
COUNTERS = ("steps", "episodes", "dropped", "late", "stale", "rejected", "duplicate", "resent",
            "lost", "td_missed", "ends_not_learned", "reset_wait")  # the last four: one node's own


# -- helpers ---------------------------------------------------------------------------------------
def domain_id() -> int:
    """A ROS domain id in 1..232 (Fast DDS exits above 232), random per run."""
    return random.Random(os.getpid() ^ time.time_ns()).randint(1, 232)


def ros_env(log_dir: Path, domain: int) -> dict[str, str]:
    from feast_rl_ros.pipeline import node_env

    return node_env(domain, log_dir / "ros_log", localhost=True)


def rss_mib(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except (OSError, ValueError):
        return None
    return None


def cpu_s(pid: int) -> float | None:
    """utime + stime of process ``pid`` in seconds (/proc/<pid>/stat)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            rest = f.read().rsplit(")", 1)[1].split()
        return (int(rest[11]) + int(rest[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


def stop_procs(procs: dict[str, subprocess.Popen], grace: float = 10.0) -> dict[str, int]:
    from feast_rl_ros.pipeline import stop_processes

    return stop_processes(procs, grace)


def slope_per_min(samples: list[tuple[float, float]]) -> float:
    """Least-squares slope of (seconds, MiB) samples, in MiB per minute."""
    if len(samples) < 2:
        return 0.0
    n = len(samples)
    mt = sum(t for t, _ in samples) / n
    mv = sum(v for _, v in samples) / n
    var = sum((t - mt) ** 2 for t, _ in samples)
    if var == 0:
        return 0.0
    return 60.0 * sum((t - mt) * (v - mv) for t, v in samples) / var


def _mean(xs: list[float]) -> float | None:
    return sum(xs) / len(xs) if xs else None


def _tail(path: Path, n: int = 15) -> list[str]:
    try:
        return path.read_text(errors="replace").splitlines()[-n:]
    except OSError:
        return []


def number(values: dict[str, str], key: str) -> float:
    try:
        return float(values.get(key, 0))
    except ValueError:
        return math.nan


def _count(values: dict[str, str], key: str) -> float | int:
    """``number``, as an int when it is one (counters)."""
    v = number(values, key)
    return int(v) if v.is_integer() else v


def is_number(v: str) -> bool:
    try:
        float(v)
    except ValueError:
        return False
    return True


def accounted(values: dict[str, str]) -> float:
    """The sensor messages env_bridge's counters account for: stepped on (a timer's steps without
    a new message are ``dropped``), lost, rejected, or sent before a reset was done
    (``reset_wait``: not an episode's start)."""
    return (number(values, "steps") - number(values, "dropped") + number(values, "lost")
            + number(values, "rejected") + number(values, "reset_wait"))


# -- the steps a node took, read off its output ----------------------------------------------------
def step_stream(keys: list[tuple[int, int]], per_episode: int, env_steps: int) -> dict[str, Any]:
    """The steps one node took (the keys of its spikes or TD errors, in the order it sent them)
    against env_bridge's steps 0 .. ``env_steps`` - 1, in episodes of ``per_episode`` steps:

    * ``skipped``: env_bridge's steps it never took = ``before_first`` + ``within_episodes`` +
      ``across_episode_ends`` + ``after_last``;
    * ``dropped_by_rule``: what the nodes' sequencer counts for them: the gap inside an episode,
      across an episode end the new episode's steps before the one taken + 1, nothing before the
      first step (and nothing after the last); ``undercount`` = ``skipped - dropped_by_rule``;
    * ``ends_taken``: episode ends among the steps taken; ``ends_jumped``: the ends passed over
      between two steps taken (``ends_not_learned`` for actor_critic);
    * ``out_of_order``: a key not after the one before (not counted otherwise).
    """
    end_t = per_episode - 1
    out: dict[str, Any] = {"steps": len(keys), "first": None, "last": None, "out_of_order": 0,
                           "before_first": 0, "within_episodes": 0, "across_episode_ends": 0,
                           "after_last": 0, "skipped": 0, "dropped_by_rule": 0, "undercount": 0,
                           "ends_taken": 0, "ends_jumped": 0}
    if not keys:
        out["skipped"] = out["after_last"] = env_steps
        return out

    def g(k: tuple[int, int]) -> int:
        return k[0] * per_episode + k[1]

    prev: tuple[int, int] | None = None
    for k in keys:
        if prev is not None and g(k) <= g(prev):
            out["out_of_order"] += 1
            continue
        out["ends_taken"] += k[1] == end_t
        if prev is not None:
            gap = g(k) - g(prev) - 1
            ended = prev[1] == end_t
            exp = (prev[0] + 1, 0) if ended else (prev[0], prev[1] + 1)
            if k[0] == exp[0]:
                out["within_episodes"] += gap
                out["dropped_by_rule"] += k[1] - exp[1]
            else:
                out["across_episode_ends"] += gap
                out["dropped_by_rule"] += k[1] + 1
            if k[0] > prev[0]:
                out["ends_jumped"] += k[0] - prev[0] - int(ended)
        prev = k
    out["first"], out["last"] = list(keys[0]), list(prev)
    out["before_first"] = g(keys[0])
    out["after_last"] = max(0, env_steps - 1 - g(prev))
    out["skipped"] = (out["before_first"] + out["within_episodes"] + out["across_episode_ends"]
                      + out["after_last"])
    out["undercount"] = out["skipped"] - out["dropped_by_rule"]
    # the episodes a node counts: from that of its first step to that of its last
    out["episodes_spanned"] = prev[0] + int(prev[1] == end_t) - keys[0][0]
    return out


# -- analysis --------------------------------------------------------------------------------------
def _sensor_summary(lines: list[str]) -> tuple[dict[str, Any], float, float]:
    """The sensor's counts and rates, and the window (monotonic start, end)."""
    done: dict[str, Any] = {}
    streamed: dict[str, Any] = {}
    mark: tuple[float, int] | None = None
    for line in lines:
        if line.startswith("DONE "):
            done = json.loads(line[5:])
        elif line.startswith("STREAMED "):
            streamed = json.loads(line[9:])
        elif line.startswith("MARK "):
            _, t, n = line.split()
            mark = (float(t), int(n))
    s: dict[str, Any] = {}
    if "error" in done:
        s["error"] = done["error"]
    if "sent_total" in done:
        s["sent_total"] = done["sent_total"]
        s["sent_by_phase"] = done["sent_by_phase"]
    if not streamed:
        return s, math.nan, math.nan
    t0, t1 = streamed["t0"], streamed["t1"]
    mark = mark or (t0, 0)
    win = max(t1 - mark[0], 1e-9)
    s.update({"stream_sent": streamed["sent"], "stream_s": round(t1 - t0, 3),
              "rate_hz_stream": round(streamed["sent"] / max(t1 - t0, 1e-9), 1),
              "sent_window": streamed["sent"] - mark[1], "window_s": round(win, 3),
              "rate_hz_window": round((streamed["sent"] - mark[1]) / win, 1),
              "missed_ticks": streamed["missed_ticks"], "interrupted": streamed["interrupted"]})
    return s, mark[0], t1


def _node_info(n: str, listener: Any, rss: list[tuple[float, float]], cpu: list[tuple[float, float]],
               w0: float, w1: float, edge: float) -> dict[str, Any]:
    rec = listener.diag[n]
    final = rec[-1][3] if rec else {}
    inwin = [r for r in rec if w0 <= r[0] <= w1]
    info: dict[str, Any] = {
        "diagnostics_received": len(rec), "levels": listener.levels[n],
        "invalid_levels": listener.bad_levels[n],
        # the counters, and any the node adds (``extra``: restarts, ...)
        "final": {**{k: _count(final, k) for k in COUNTERS},
                  **{k: _count(final, k) for k in final if k not in COUNTERS and is_number(final[k])}}
        if final else {},
        "final_message": rec[-1][2] if rec else None}
    if len(inwin) >= 2:
        (ta, _, _, va), (tb, _, _, vb) = inwin[0], inwin[-1]
        info["window"] = {k: _count(vb, k) - _count(va, k) for k in COUNTERS}
        info["steps_per_duration"] = round(info["window"]["steps"] / (tb - ta), 1)
        sps = [number(r[3], "steps_per_s") for r in inwin[1:]]
        info["steps_per_s_reported"] = {"mean": round(_mean(sps), 1), "min": min(sps), "max": max(sps)}
    samples = [(t - w0, v) for t, v in rss if w0 <= t <= w1]
    first = [v for t, v in samples if t <= edge]
    last = [v for t, v in samples if t >= (w1 - w0) - edge]
    if first and last:
        info["rss_mib"] = {"at_start": round(rss[0][1], 2), "first": round(_mean(first), 2),
                           "last": round(_mean(last), 2), "at_end": round(rss[-1][1], 2),
                           "growth": round(_mean(last) - _mean(first), 2),
                           "slope_per_min": round(slope_per_min(samples), 3),
                           "max": round(max(v for _, v in samples), 2),
                           "samples": [[round(t, 1), round(v, 2)] for t, v in samples]}
    c = [(t, v) for t, v in cpu if w0 <= t <= w1]
    if len(c) >= 2:
        info["cpu_percent_window"] = round(100 * (c[-1][1] - c[0][1]) / (c[-1][0] - c[0][0]), 1)
    return info


def analyse(result: dict[str, Any], listener: Any, rss: dict[str, list[tuple[float, float]]],
            cpu: dict[str, list[tuple[float, float]]], procs: dict[str, subprocess.Popen],
            codes: dict[str, int], died: dict[str, float], sensor_lines: list[str],
            logs: dict[str, Path], args: argparse.Namespace) -> dict[str, Any]:
    timer = args.bridge_rate > 0
    sensor, w0, w1 = _sensor_summary(sensor_lines)
    if "error" in sensor:
        result["errors"].append(f"sensor: {sensor['error']}")
    result["sensor"] = sensor
    edge = min(10.0, args.duration / 3)  # the "first 10 s" and "last 10 s" of the window

    nodes: dict[str, Any] = {}
    for n in NODES:
        info = {"alive_until_stop": n not in died, "exit_code": codes.get(n),
                **_node_info(n, listener, rss[n], cpu[n], w0, w1, edge)}
        if n in died or codes.get(n) not in (0, None):
            info["log_tail"] = _tail(logs[n])
        nodes[n] = info
    result["nodes"] = nodes
    for n in ("sensor", "bench"):
        c = [(t, v) for t, v in cpu[n] if w0 <= t <= w1]
        if len(c) >= 2:
            result["config"][f"{n}_cpu_percent_window"] = round(100 * (c[-1][1] - c[0][1])
                                                                / (c[-1][0] - c[0][0]), 1)

    # accounting over the whole run (final counters, after the drain)
    fin = {n: nodes[n]["final"] for n in NODES}
    td = dict(listener.td)
    acc: dict[str, Any] = {}
    per_episode = args.episode_steps + 1
    if sensor.get("sent_total") is not None and all(fin.values()):
        eb = fin["env_bridge"]
        sent, eb_steps = sensor["sent_total"], int(eb["steps"])
        head = result["phases"].get("opening", {}).get("unobserved_before_first", 0)
        e: dict[str, Any] = {"sent": sent, "steps": eb["steps"], "lost": eb["lost"],
                             "rejected": eb["rejected"], "dropped": eb["dropped"],
                             "reset_wait": eb.get("reset_wait", 0),
                             "unobserved_before_first": head}
        if timer:
            e["identity"] = "steps - dropped + lost + rejected + reset_wait <= sent"
            e["superseded_between_ticks"] = sent - head - accounted(
                {k: str(v) for k, v in eb.items()})
            e["holds"] = e["superseded_between_ticks"] >= 0
            e["exact"] = None
        else:
            e["identity"] = ("steps + lost + rejected + reset_wait + unobserved_before_first =="
                             " sent")
            e["residual"] = sent - eb["steps"] - eb["lost"] - eb["rejected"] - e["reset_wait"] - head
            e["exact"] = e["residual"] == 0
            e["steps_plus_lost_equals_sent"] = eb["steps"] + eb["lost"] == sent
        acc["env_bridge"] = e
        for n, keys, received in (("clustering", listener.spikes, len(listener.spikes)),
                                  ("actor_critic", listener.td_keys, td["received"])):
            f, s = fin[n], step_stream(keys, per_episode, eb_steps)
            d: dict[str, Any] = {
                "steps_in": eb_steps, "steps": f["steps"], "dropped": f["dropped"],
                "steps_plus_dropped": f["steps"] + f["dropped"],
                "unaccounted": eb_steps - f["steps"] - f["dropped"],
                "received_by_bench": received,
                "stream_complete": received == len(keys) == f["steps"] and s["out_of_order"] == 0,
                "stream": s,
                "dropped_as_documented": f["dropped"] == s["dropped_by_rule"],
            }
            d["identity_exact"] = d["unaccounted"] == 0  # steps + dropped == steps in
            d["unaccounted_is_undercount"] = d["unaccounted"] == s["undercount"]
            d["episodes"] = f["episodes"]
            d["ends_taken"] = s["ends_taken"]
            d["ends_jumped"] = s["ends_jumped"]
            if n == "actor_critic":
                d["ends_not_learned"] = f["ends_not_learned"]
                d["episodes_accounted"] = (f["episodes"] == s["ends_taken"] + f["ends_not_learned"]
                                           and f["ends_not_learned"] == s["ends_jumped"])
            else:
                # clustering gives up on a clustered step's TD error (td_missed) when a newer one
                # is applied first.  At least every clustered step without a TD error but an
                # episode's last (a new episode overtakes that one: counted late) ends so; also
                # those whose TD error it did not get (its reader queue of 50 overflowed), which
                # the bench cannot see: a lower bound.  Below it: steps given up on uncounted
                learned = set(listener.td_keys)
                d["td_missed"] = f["td_missed"]
                d["td_missed_lower_bound"] = sum(1 for k in keys if k not in learned
                                                 and k[1] != per_episode - 1)
                d["awaiting_td"] = int(f.get("awaiting_td", 0))  # still waiting when stopped
                d["td_missed_uncounted"] = max(0, d["td_missed_lower_bound"] - f["td_missed"]
                                               - d["awaiting_td"])
                # the bound needs every TD error actor_critic sent (the bench's reader can fall
                # behind on a busy machine: then it is not checked)
                d["td_stream_complete"] = len(listener.td_keys) == fin["actor_critic"]["steps"]
                if not d["td_stream_complete"]:
                    result["warnings"].append("the bench missed TD errors: td_missed not checked")
                elif d["td_missed_uncounted"]:
                    result["errors"].append(
                        f"clustering gave up on at least {d['td_missed_uncounted']} TD errors without"
                        " counting them in td_missed")
                d["episodes_accounted"] = f["episodes"] == s["ends_taken"] + s["ends_jumped"]
            acc[n] = d
        ep = {n: fin[n]["episodes"] for n in NODES}
        acc["episodes"] = {
            **ep,
            "env_bridge_minus_clustering": ep["env_bridge"] - ep["clustering"],
            "env_bridge_minus_actor_critic": ep["env_bridge"] - ep["actor_critic"],
            "clustering_minus_actor_critic": ep["clustering"] - ep["actor_critic"],
            # a node counts the episodes from that of its first step to that of its last
            "expected_env_bridge_minus_clustering":
                ep["env_bridge"] - acc["clustering"]["stream"].get("episodes_spanned", 0),
            "expected_env_bridge_minus_actor_critic":
                ep["env_bridge"] - acc["actor_critic"]["stream"].get("episodes_spanned", 0)}
    result["accounting"] = acc
    for k in ("min", "max"):
        td[k] = None if not math.isfinite(td[k]) else round(td[k], 6)
    td["first_key"] = list(listener.td_keys[0]) if listener.td_keys else None
    td["last_key"] = list(listener.td_keys[-1]) if listener.td_keys else None
    result["td"] = td
    lag = [(t - w0, v) for t, v in listener.lag if w0 <= t <= w1]
    lf = [v for t, v in lag if t <= edge]
    ll = [v for t, v in lag if t >= (w1 - w0) - edge]
    srt = sorted(v for _, v in lag)
    result["lag_steps"] = {"first": _mean(lf), "last": _mean(ll),
                           "median": srt[len(srt) // 2] if srt else None,
                           "p95": srt[int(0.95 * (len(srt) - 1))] if srt else None,
                           "max": srt[-1] if srt else None}

    growth_ok = all("rss_mib" in nodes[n] and nodes[n]["rss_mib"]["growth"] < args.max_rss_growth
                    and nodes[n]["rss_mib"]["slope_per_min"] < args.max_rss_slope for n in NODES)
    checks: dict[str, bool] = {
        "memory_flat": growth_ok,
        "td_finite": td["nonfinite"] == 0 and td["undecodable"] == 0,
        "td_received": td["received"] > 0,
        "nodes_alive": not died and all(codes.get(n) == 0 for n in NODES),
        "no_errors": not result["errors"],
        "diagnostics_level_valid": all(nodes[n]["diagnostics_received"] > 0
                                       and not nodes[n]["invalid_levels"] for n in NODES),
        "td_zero_at_episode_start": td["new_episode_nonzero"] == 0,
    }
    if not timer:
        cl, ac = acc.get("clustering", {}), acc.get("actor_critic", {})
        checks.update({
            "env_bridge_exact": acc.get("env_bridge", {}).get("exact") is True,
            "streams_complete": bool(cl.get("stream_complete")) and bool(ac.get("stream_complete")),
            "clustering_dropped_as_documented": bool(cl.get("dropped_as_documented"))
            and bool(cl.get("unaccounted_is_undercount")),
            "actor_critic_dropped_as_documented": bool(ac.get("dropped_as_documented"))
            and bool(ac.get("unaccounted_is_undercount")),
            "episode_ends_accounted": bool(cl.get("episodes_accounted"))
            and bool(ac.get("episodes_accounted")),
        })
    result["checks"] = checks
    result["ok"] = all(checks.values())
    return result


