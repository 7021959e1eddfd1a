"""The learner ``feast-rl train`` runs (the batched, fused :class:`Agent` on :class:`EnvBatch`)
against the plain-numpy oracle of :mod:`feast_rl_ros.core.reference`, step for step over whole
episodes: winners, TD errors and actions at every step, weights, thresholds, spike counts and
scheduled values at every episode end, for every reading, batch 2 (agent ``b`` against the
oracle seeded ``seed + b``), with the learning switch off and on."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from feast_rl_ros.config import Preset, load_preset
from feast_rl_ros.core.agent import Agent
from feast_rl_ros.core.reference import ReferenceAgent, run_episodes
from feast_rl_ros.envs import EnvBatch
from feast_rl_ros.experiments.batch import resolve_bounds

ENVS = {  # name: (preset, time limit): short limits, so episodes end both ways in a few steps
    "cart_pole": ("cart_pole", 20),          # Table 3 (b)
    "acrobot_c": ("acrobot_table3", 120),    # Table 3 (c), two layers, 6 groups
    "mountain_car": ("mountain_car", 100),   # Table 3 (a)
}

EVERY_READING: dict[str, dict[str, dict]] = {
    "as_shipped": {},
    "eta_th": {"clustering": {"eta_th": 0.05}},
    "tau_i": {"clustering": {"tau_i": 3.0}},
    "eta_td_decay": {"clustering": {"eta_td_decay_factor": 0.01, "eta_td_decay_episodes": 2.0}},
    "decay_exponential": {"clustering": {"decay_mode": "exponential", "eta_decay_episodes": 2.0,
                                         "theta_open_decay_episodes": 3.0}},
    "decay_exponential_to_0": {"clustering": {"decay_mode": "exponential", "eta_decay_factor": 0.0,
                                              "eta_decay_episodes": 3.0}},
    "decay_step": {"clustering": {"decay_mode": "step", "eta_decay_episodes": 1.0,
                                  "theta_open_decay_episodes": 2.0, "eta_td_decay_factor": 0.1,
                                  "eta_td_decay_episodes": 2.0}},
    "decay_unit_step": {"clustering": {"decay_unit": "step", "eta_decay_episodes": 40.0,
                                       "theta_open_decay_episodes": 70.0}},
    "epsilon_exponential": {"actor_critic": {"epsilon_decay_mode": "exponential",
                                             "epsilon_decay_episodes": 3.0}},
    "epsilon_step": {"actor_critic": {"epsilon_decay_mode": "step", "epsilon_decay_episodes": 1.0}},
    "epsilon_unit_step": {"actor_critic": {"epsilon_decay_unit": "step",
                                           "epsilon_decay_episodes": 50.0}},
    "epsilon_restart": {"actor_critic": {"epsilon_restart": "episode", "epsilon_decay_episodes": 15.0}},
    "winner_nearest": {"clustering": {"winner_rule": "nearest"}},
    "trace_on_eligible": {"clustering": {"trace_on": "eligible"}},
    "td_input_current": {"clustering": {"td_input": "current"}},
    "td_timing_before": {"clustering": {"td_timing": "before", "td_trace_floor": 1e-6}},
    "td_trace_floor": {"clustering": {"td_trace_floor": 0.5, "td_timing": "after"}},
    "td_layers_last": {"clustering": {"td_layers": "last"}},
    "td_clip_off": {"clustering": {"td_clip": False, "eta_td": 0.5}},
    "td_clip_binding": {"clustering": {"td_clip": True, "eta_td": 5.0}},
    "no_clip_obs": {"clustering": {"clip_obs": False}},
    "w_init_center": {"clustering": {"w_init": "center"}},
    "theta_init": {"clustering": {"theta_init": 0.1}},
    "theta_init_diameter": {"clustering": {"theta_init": 1.0, "theta_init_mode": "diameter"}},
    "hidden_w_init": {"clustering": {"hidden_w_init": 0.5}},
    "theta_open_layer": {"clustering": {"theta_open_scope": "layer"}},
    "static": {"clustering": {"plasticity": False}},
    "no_td": {"clustering": {"eta_td": 0.0}},
    "trace_gamma": {"actor_critic": {"trace_gamma": True}},
    "init_value": {"actor_critic": {"init_value": 0.5}},
    "terminal_reward_0": {"env_bridge": {"replace_terminal_reward": True, "terminal_reward": 0.0}},
    "time_limit_terminal": {"env_bridge": {"time_limit": "terminal"}},
    "many_at_once": {
        "clustering": {"theta_open_scope": "layer", "theta_init": 0.5,
                       "theta_init_mode": "diameter", "decay_mode": "step", "decay_unit": "step",
                       "eta_decay_episodes": 30.0, "winner_rule": "nearest", "td_timing": "before",
                       "eta_th": 0.02, "trace_on": "eligible"},
        "actor_critic": {"epsilon_restart": "episode", "epsilon_decay_mode": "exponential",
                         "epsilon_decay_episodes": 25.0, "trace_gamma": True},
        "env_bridge": {"time_limit": "terminal", "replace_terminal_reward": True}},
}
"""Every reading the learner supports, each changed alone from the preset (decay times short, so
that the schedules move within a few episodes), and many of them together."""

EPISODES = 3
BATCH = 2
SEED = 7


def preset_of(env: str, reading: dict[str, dict]) -> Preset:
    name, limit = ENVS[env]
    over = {sec: dict(v) for sec, v in reading.items()}
    over.setdefault("env_bridge", {}).setdefault("max_episode_steps", limit)
    return load_preset(name, over).with_seed(SEED)


def kernel_state(agent: Agent, b: int) -> dict[str, np.ndarray]:
    """Agent ``b``'s weights, thresholds, spike counts and scheduled values."""
    out = {}
    for i, layer in enumerate(agent.clustering.layers):
        for k, v in (("w", layer.w), ("theta", layer.theta), ("wins", layer.wins)):
            out[f"layer{i}.{k}"] = v[b].copy()
    s = agent.actor_critic.state
    out.update({"w_v": s.w_v[b].copy(), "w_a": s.w_a[b].copy(),
                "rates": agent.clustering.rates[:, b].copy(),
                "eps": np.array(agent.actor_critic.eps[b])})
    return out


def run_kernel(preset: Preset, learning_at: Callable[[int], bool] | None = None,
               stages: bool = False) -> tuple[list[list], list[list], list[list[bool]]]:
    """The loop of ``experiments/batch.py`` (EnvBatch, next-step autoreset, finished agents
    paused): per agent its steps (winner, delta, actions), its episode ends (length, terminated,
    state) and the learning switch at each of its steps."""
    env = EnvBatch(preset.env, BATCH)
    preset = resolve_bounds(preset, env.observation_space)
    agent = Agent(preset.clustering, preset.actor_critic, env.obs_dim, env.n_actions, BATCH)
    if stages:
        agent._fused = False
    steps: list[list] = [[] for _ in range(BATCH)]
    ends: list[list] = [[] for _ in range(BATCH)]
    switch: list[list[bool]] = [[] for _ in range(BATCH)]
    active = np.ones(BATCH, dtype=np.bool_)
    obs = env.reset()
    reward, term, trunc = env._reward, env._term, env._trunc
    tick = 0
    while active.any():
        on = True if learning_at is None else learning_at(tick)
        agent.learning = on
        actions, delta, winner = agent.step(obs, reward, term, trunc,
                                            None if active.all() else active)
        for b in np.flatnonzero(active):
            steps[b].append((int(winner[b]), float(delta[b]), actions[b].copy()))
            switch[b].append(on)
        for b, length, _ in env.finished:
            ends[b].append((length, bool(term[b]), kernel_state(agent, b)))
            if len(ends[b]) >= EPISODES:
                active[b] = False
        obs, reward, term, trunc = env.step(actions, active)
        tick += 1
    return steps, ends, switch


def assert_equal_to_oracle(preset: Preset, learning_at: Callable[[int], bool] | None = None,
                           stages: bool = False) -> list[bool]:
    """Run both; returns whether each episode of the oracle ended at a true terminal state."""
    steps, ends, switch = run_kernel(preset, learning_at, stages)
    kinds = []
    for b in range(BATCH):
        p = resolve_bounds(preset.with_seed(SEED + b), EnvBatch(preset.env, 1).observation_space)
        dim = len(p.clustering.obs_low)
        oracle = ReferenceAgent(p.clustering, p.actor_critic, dim, [int(n) for n in
                                                                  EnvBatch(p.env, 1).n_actions])
        episodes = run_episodes(oracle, p.env, EPISODES, learning=switch[b])
        flat = [rec for ep in episodes for rec in ep.steps]
        assert len(flat) == len(steps[b]), f"agent {b}: {len(steps[b])} steps, oracle {len(flat)}"
        for n, (rec, (winner, delta, actions)) in enumerate(zip(flat, steps[b], strict=True)):
            where = f"agent {b}, step {n}"
            assert rec.winner == winner, f"{where}: winner {winner}, oracle {rec.winner}"
            np.testing.assert_allclose(delta, rec.delta, rtol=1e-12, atol=1e-12, err_msg=where)
            want = np.full_like(actions, -1) if rec.actions is None else rec.actions
            np.testing.assert_array_equal(actions, want, err_msg=where)
        last_step = np.cumsum([len(ep.steps) for ep in episodes]) - 1
        for e, (ep, (length, terminated, state)) in enumerate(zip(episodes, ends[b], strict=True)):
            assert (ep.length, ep.terminated) == (length, terminated), f"agent {b}, episode {e}"
            for key, value in ep.state.items():
                if key in ("rates", "eps") and not switch[b][last_step[e]]:
                    continue  # learning off: the learner refreshes them at its next learned step
                np.testing.assert_allclose(state[key], value, rtol=1e-12, atol=1e-12,
                                           err_msg=f"agent {b}, end of episode {e}: {key}")
            kinds.append(ep.terminated)
    return kinds


@pytest.mark.parametrize("reading", list(EVERY_READING))
@pytest.mark.parametrize("env", list(ENVS))
def test_the_learner_equals_the_oracle(env, reading):
    assert_equal_to_oracle(preset_of(env, EVERY_READING[reading]))


@pytest.mark.parametrize("env", list(ENVS))
def test_with_the_learning_switch_off_and_on_again(env):
    """Learning off from the 20th to the 60th step of the batch (greedy, nothing learned, no
    schedule moves), then on again: still equal."""
    reading = {"actor_critic": {"epsilon_restart": "episode", "epsilon_decay_episodes": 30.0},
               "clustering": {"decay_unit": "step", "eta_decay_episodes": 50.0}}
    assert_equal_to_oracle(preset_of(env, reading), learning_at=lambda t: not 20 <= t < 60)
    assert_equal_to_oracle(preset_of(env, {}), learning_at=lambda t: not 20 <= t < 60)


@pytest.mark.parametrize("reading", ["as_shipped", "decay_unit_step", "epsilon_restart",
                                     "theta_open_layer", "many_at_once"])
def test_the_stage_by_stage_path_equals_the_oracle(reading):
    """The ROS nodes' path (one stage after the other) on Acrobot (c), the same oracle."""
    assert_equal_to_oracle(preset_of("acrobot_c", EVERY_READING[reading]), stages=True)


def test_the_episodes_end_both_ways():
    """The CartPole runs above cover terminated and truncated ends (a test that cannot tell them
    apart would not check V(t+1) = 0)."""
    kinds = assert_equal_to_oracle(preset_of("cart_pole", {}))
    assert any(kinds) and not all(kinds), kinds
    assert not any(assert_equal_to_oracle(preset_of("acrobot_c", {})))  # all cut by the limit
    assert all(assert_equal_to_oracle(preset_of("acrobot_c",
                                                EVERY_READING["time_limit_terminal"])))


def test_the_oracle_sees_a_wrong_kernel(monkeypatch):
    """The comparison fails when the kernel does something else (here: eq. 5's eta_th off)."""
    preset = preset_of("acrobot_c", {"clustering": {"eta_th": 0.05}})
    wrong = preset_of("acrobot_c", {"clustering": {"eta_th": 0.04}})
    steps, ends, switch = run_kernel(wrong)
    monkeypatch.setattr(f"{__name__}.run_kernel", lambda *a, **k: (steps, ends, switch))
    with pytest.raises(AssertionError):
        assert_equal_to_oracle(preset)
