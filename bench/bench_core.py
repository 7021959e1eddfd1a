"""Learner speed on CartPole-v1 (preset b), measured in one run; prints ratios, asserts nothing.

    python bench/bench_core.py [--episodes 100]

* raw gymnasium CartPole-v1 ``env.step`` rate (``gym.make``, with its wrappers);
* env + agent steps per second through :func:`feast_rl_ros.experiments.runner.train`;
* agent-only cost per step, replaying recorded observations, as a ratio of one ``env.step``;
* throughput of 10 seeds in one call (batched; 1 or 2 processes, new or kept from an earlier
  call; native vector env) vs the same 10 seeds as 10 single-seed calls in one process;
* ``feast-rl train`` as a user runs it: 10 single-seed invocations against one for 10 seeds, and
  the default ``--workers`` against ``--workers 1`` on a short and on a long run (``--long``
  episodes; there also ``--workers 2``), with the start-up of spawned workers and the
  efficiency of two (the figures the default is chosen on) measured.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

from feast_rl_ros.config import load_preset
from feast_rl_ros.core.agent import Agent
from feast_rl_ros.experiments.parallel import EFFICIENCY, kept_workers, startup_seconds
from feast_rl_ros.experiments.runner import train


def env_step_seconds(n: int = 50_000) -> float:
    env = gym.make("CartPole-v1")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = rng.integers(0, 2, n)
    t = time.perf_counter()
    for a in acts:
        _, _, te, tr, _ = env.step(int(a))
        if te or tr:
            env.reset()
    return (time.perf_counter() - t) / n


def agent_step_seconds(preset, n: int = 50_000) -> float:
    env = gym.make("CartPole-v1")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    rec_obs, rec_r, rec_t = [], [], []
    for _ in range(n):
        _, r, te, tr, _ = env.step(int(rng.integers(0, 2)))
        o = env.unwrapped.state
        rec_obs.append(np.array(o, dtype=np.float64).reshape(1, 4))
        rec_r.append(np.array([r]))
        rec_t.append(np.array([te or tr]))
        if te or tr:
            env.reset()
    agent = Agent(preset.clustering, preset.actor_critic, 4, [2])
    f = np.zeros(1, dtype=np.bool_)
    agent.step(rec_obs[0], rec_r[0], f, f)  # compile
    t = time.perf_counter()
    for o, r, d in zip(rec_obs, rec_r, rec_t, strict=True):
        agent.step(o, r, d, f)
    return (time.perf_counter() - t) / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--long", type=int, default=1000, help="episodes of the long CLI run")
    args = ap.parse_args()
    preset = load_preset("cart_pole")
    train(preset, 2, 1)  # compile the kernels outside the timings
    train(preset, 2, 2)

    t_env = env_step_seconds()
    t_agent = agent_step_seconds(preset)
    single = train(preset, args.episodes, 1)
    print(f"gymnasium CartPole-v1 env.step:        {1 / t_env:12,.0f} steps/s ({t_env * 1e6:.2f} us)")
    print(f"agent only (preset b), per step:       {1 / t_agent:12,.0f} steps/s ({t_agent * 1e6:.2f} us)")
    print(f"agent cost / env.step cost:            {t_agent / t_env:12.2f}")
    print(f"env + agent, 1 seed (train):           {single.steps / single.seconds:12,.0f} steps/s")

    seeds = 10
    t = time.perf_counter()
    steps_seq = 0
    for s in range(seeds):
        steps_seq += train(preset.with_seed(s), args.episodes, 1).steps
    rate_seq = steps_seq / (time.perf_counter() - t)
    print(f"{seeds} seeds x {args.episodes} episodes, {seeds} single-seed calls: {rate_seq:10,.0f} steps/s")
    rates: dict[str, float] = {}
    for label, kw in (("one call, batched, 1 process", {"workers": 1}),
                      ("one call, batched, 2 new processes", {"workers": 2}),
                      ("one call, batched, 2 kept processes", {"workers": 2, "kept": True}),
                      ("one call, native vector env", {"native": True})):
        with kept_workers():
            if kw.pop("kept", False):
                train(preset, 2, seeds, **kw)  # an earlier call of the experiment starts them
            t = time.perf_counter()
            r = train(preset, args.episodes, seeds, **kw)
            rate = r.steps / (time.perf_counter() - t)
        rates[label] = rate
        print(f"{seeds} seeds x {args.episodes} episodes, {label}: {rate:10,.0f} steps/s"
              f" = {rate / rate_seq:.2f}x the single-seed calls")
    cli_calls(args.episodes, seeds)
    for episodes in (args.episodes, args.long):
        default_against_one(episodes, seeds, with_two=episodes == args.long)


def cli_calls(episodes: int, seeds: int) -> None:
    """The same comparison as a user makes it: separate ``feast-rl train`` invocations (each pays
    the interpreter start, imports and cached-kernel load) vs one invocation for all seeds."""
    import subprocess
    import sys
    import tempfile

    exe = [sys.executable, "-m", "feast_rl_ros.cli", "train", "--preset", "cart_pole",
           "--episodes", str(episodes)]
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        for s in range(seeds):
            subprocess.run([*exe, "--seeds", "1", "--seed", str(s), "--out", f"{tmp}/s{s}"],
                           check=True, capture_output=True)
        t_single = time.perf_counter() - t
        t = time.perf_counter()
        subprocess.run([*exe, "--seeds", str(seeds), "--out", f"{tmp}/all"], check=True,
                       capture_output=True)
        t_batch = time.perf_counter() - t
    print(f"{seeds} x `feast-rl train --seeds 1`: {t_single:.1f} s; one `feast-rl train --seeds"
          f" {seeds}`: {t_batch:.1f} s; ratio {t_single / t_batch:.2f}x")


def default_against_one(episodes: int, seeds: int, with_two: bool = False) -> None:
    """``feast-rl train --seeds 10`` with the default ``--workers`` against ``--workers 1`` (the
    default must never be slower), and, where the default spawned workers, what they cost to
    start (the figure the default is chosen on) and what share of the cores they learned with."""
    import subprocess
    import sys
    import tempfile

    exe = [sys.executable, "-m", "feast_rl_ros.cli", "train", "--preset", "cart_pole",
           "--episodes", str(episodes), "--seeds", str(seeds)]
    times, said = {}, ""
    runs = [("--workers 1", ["--workers", "1"]), ("default", [])]
    if with_two:
        runs.append(("--workers 2", ["--workers", "2"]))
    with tempfile.TemporaryDirectory() as tmp:
        for label, extra in runs:
            t = time.perf_counter()
            done = subprocess.run([*exe, *extra, "--out", f"{tmp}/{len(times)}"], check=True,
                                  capture_output=True, text=True)
            times[label] = time.perf_counter() - t
            said += "".join(line for line in done.stderr.splitlines(keepends=True)
                            if "worker processes" in line)
    print(f"{seeds} seeds x {episodes} episodes, `feast-rl train`: default --workers"
          f" {times['default']:.1f} s, --workers 1 {times['--workers 1']:.1f} s; ratio"
          f" {times['--workers 1'] / times['default']:.2f}x")
    startup = startup_seconds()
    print(f"  default chose: {said.strip() or 'one process'}; a worker's start-up now"
          f" {startup:.2f} s (median of the last measured)")
    if with_two:  # --workers 2 took startup + T1 / (2 * efficiency)
        eff = times["--workers 1"] / (2 * max(times["--workers 2"] - startup, 1e-3))
        print(f"  --workers 2: {times['--workers 2']:.1f} s; the efficiency of two workers"
              f" {eff:.2f} (parallel.EFFICIENCY assumes {EFFICIENCY:.2f})")


if __name__ == "__main__":
    main()
