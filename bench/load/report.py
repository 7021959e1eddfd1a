"""The printed report of ``bench/bench_load.py``."""

from __future__ import annotations

import math
from typing import Any

from .accounting import NODES


# -- report ----------------------------------------------------------------------------------------
def _f(v: Any, spec: str = ",.0f") -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return format(v, spec)


def print_report(r: dict[str, Any]) -> None:
    c, s, ph = r["config"], r["sensor"], r["phases"]
    print(f"free-running load: {c['cores']} cores, load average {c['load_average_start']} ->"
          f" {c.get('load_average_end')}; env_bridge rate_hz {c['bridge_rate_hz']}"
          f" ({'one step per message' if not c['bridge_rate_hz'] else 'timer'}), episodes of"
          f" {c['max_episode_steps'] + 1} steps; {c.get('seconds')} s in all, CPU of the sensor"
          f" {_f(c.get('sensor_cpu_percent_window'), '.0f')} %, of this bench"
          f" {_f(c.get('bench_cpu_percent_window'), '.0f')} %")
    if "sent_window" in s:
        print(f"fake sensor: {s['sent_window']:,} joint_states + reward sent in the {s['window_s']:.1f} s"
              f" window = {s['rate_hz_window']:,.1f} Hz (target {c['rate_hz']:g}; missed ticks"
              f" {s['missed_ticks']}); {s.get('sent_total', 0):,} in all ({s.get('sent_by_phase')},"
              f" the stream incl. {c['warmup_s']:g} s warm-up)")
    op, cl, dr = ph.get("opening", {}), ph.get("closing", {}), ph.get("drain", {})
    print(f"phases: ready after {ph.get('ready_s')} s; opening {op.get('messages')} message(s),"
          f" {op.get('unobserved_before_first')} unobserved, {op.get('seconds')} s; closing"
          f" {cl.get('messages')} message(s), all accounted {cl.get('all_accounted')}, {cl.get('seconds')} s;"
          f" drain settled {dr.get('settled')}, {dr.get('seconds')} s")
    print(f"{'node':<13}{'steps/s':>8}{'(min)':>6}{'st/dur':>7}{'steps':>8}{'dropped':>8}{'lost':>7}"
          f"{'late':>7}{'td_mis':>7}{'ends_nl':>8}  {'RSS start':>9}{'first10':>8}{'last10':>7}{'end':>7}"
          f"{'growth':>7}{'MiB/min':>8}{'cpu%':>6} exit")
    for n in NODES:
        i = r["nodes"][n]
        w, m = i.get("window", {}), i.get("rss_mib", {})
        sps = i.get("steps_per_s_reported", {})
        print(f"{n:<13}{_f(sps.get('mean')):>8}{_f(sps.get('min')):>6}{_f(i.get('steps_per_duration')):>7}"
              f"{_f(w.get('steps')):>8}{_f(w.get('dropped')):>8}{_f(w.get('lost')):>7}{_f(w.get('late')):>7}"
              f"{_f(w.get('td_missed')):>7}{_f(w.get('ends_not_learned')):>8}  "
              f"{_f(m.get('at_start'), '.1f'):>9}{_f(m.get('first'), '.1f'):>8}{_f(m.get('last'), '.1f'):>7}"
              f"{_f(m.get('at_end'), '.1f'):>7}{_f(m.get('growth'), '+.2f'):>7}"
              f"{_f(m.get('slope_per_min'), '+.2f'):>8}{_f(i.get('cpu_percent_window'), '.0f'):>6}"
              f" {i['exit_code']}" + ("" if i["alive_until_stop"] else "  DIED"))
    print("  (steps/s: the nodes' own steps_per_s over the window; st/dur and the counters: the"
          " window's deltas; RSS in MiB: first sample, first/last 10 s means, last sample)")
    a = r["accounting"]
    if a:
        e = a["env_bridge"]
        if "residual" in e:
            print(f"env_bridge:   sent {e['sent']:,} = steps {e['steps']:,.0f} + lost {e['lost']:,.0f}"
                  f" + rejected {e['rejected']:,.0f} + unobserved before its first"
                  f" {e['unobserved_before_first']}"
                  f" + residual {e['residual']:,.0f}: " + ("exact" if e["exact"] else "NOT EXACT"))
        else:
            print(f"env_bridge:   sent {e['sent']:,}; steps - dropped + lost + rejected ="
                  f" {e['sent'] - e['superseded_between_ticks'] - e['unobserved_before_first']:,.0f}"
                  f" ({e['superseded_between_ticks']:,.0f} superseded between timer ticks)")
        for n in ("clustering", "actor_critic"):
            d, st = a[n], a[n]["stream"]
            print(f"{n + ':':<13} steps {d['steps']:,.0f} + dropped {d['dropped']:,.0f} ="
                  f" {d['steps_plus_dropped']:,.0f} of {d['steps_in']:,} env steps (unaccounted"
                  f" {d['unaccounted']:,.0f}"
                  + (", exact" if d["identity_exact"] else "") + f"); read off its"
                  f" {'spikes' if n == 'clustering' else 'TD errors'} ({d['received_by_bench']:,} received):"
                  f" skipped {st['skipped']:,} = {st['before_first']} before its first +"
                  f" {st['within_episodes']:,} inside episodes + {st['across_episode_ends']:,} across"
                  f" episode ends + {st['after_last']} after its last; by its rule {st['dropped_by_rule']:,}"
                  f" (undercount {st['undercount']:,}): dropped as documented {d['dropped_as_documented']}")
        ac, cl, ep = a["actor_critic"], a["clustering"], a["episodes"]
        print(f"episodes: env_bridge {ep['env_bridge']:.0f}, clustering {ep['clustering']:.0f}"
              f" ({cl['ends_taken']} ends clustered + {cl['ends_jumped']} jumped over), actor_critic"
              f" {ep['actor_critic']:.0f} ({ac['ends_taken']} ends learned + {ac['ends_not_learned']:.0f}"
              f" not learned; {ac['ends_jumped']} jumped over in the TD stream); env_bridge minus"
              f" clustering {ep['env_bridge_minus_clustering']:.0f} (expected"
              f" {ep['expected_env_bridge_minus_clustering']:.0f}), minus actor_critic"
              f" {ep['env_bridge_minus_actor_critic']:.0f} (expected"
              f" {ep['expected_env_bridge_minus_actor_critic']:.0f}); clustering td_missed"
              f" {cl['td_missed']:,.0f} (at least {cl['td_missed_lower_bound']:,}: its clustered steps"
              " without a TD error, episode ends aside)")
    td = r["td"]
    print(f"TD errors: {td['received']:,} received (actor_critic steps"
          f" {_f(r['nodes']['actor_critic'].get('final', {}).get('steps'))}), {td['finite']:,} finite,"
          f" {td['nonfinite']} non-finite, range [{td['min']}, {td['max']}]; {td['new_episodes']}"
          f" episode starts, {td['new_episode_nonzero']} with a nonzero TD")
    lv = {n: r["nodes"][n]["levels"] for n in NODES}
    print(f"diagnostics levels (level: statuses): {lv}")
    lag = r["lag_steps"]
    print(f"lag env_bridge step - newest TD step (at each env_bridge status): first-10-s mean"
          f" {_f(lag['first'], '.1f')}, last-10-s mean {_f(lag['last'], '.1f')}, median"
          f" {_f(lag['median'])}, p95 {_f(lag['p95'])}, max {_f(lag['max'])} steps")
    for err in r["errors"]:
        print(f"error: {err}")
    for w in r.get("warnings", []):
        print(f"warning: {w}")
    bad = [k for k, v in r["checks"].items() if not v]
    print("verdict: " + ("OK" if r["ok"] else "FAIL (" + ", ".join(bad) + ")")
          + f"  [flat: growth < {c['max_rss_growth_mib']:g} MiB and slope <"
            f" {c['max_rss_slope_mib_per_min']:g} MiB/min]")


