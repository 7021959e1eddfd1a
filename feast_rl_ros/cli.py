"""The ``feast-rl`` command: train, and (as they land) run the ROS pipeline and experiments."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import NoReturn

from .clitools import MAX_EPISODES, MAX_SEEDS, SAVE_EVERY, bounded_float, bounded_int, namespace_arg
from .config import PresetError, load_preset, preset_names
from .core.checkpoint import CheckpointError


def _progress(total: int, initial: int = 0, desc: str = "episodes"):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=desc, unit="ep", dynamic_ncols=True,
                file=sys.stderr, mininterval=0.5)


def cmd_train(args: argparse.Namespace) -> int:
    from .clitools import (
        StopOnSignal,
        checked_env,
        checked_workers,
        merge,
        prepare_out,
        seed_overrides,
        state_warnings,
    )
    from .config import set_overrides
    from .experiments.batch import check_algo
    from .experiments.periodic import AUTO, train_and_save
    from .experiments.plots import learning_curves
    from .experiments.store import check_resumable, save_run
    from .params_file import Value

    overrides = merge(seed_overrides(args.seed), set_overrides(args.set))
    if args.env_id:
        overrides["env_bridge"]["env_id"] = Value(args.env_id, f"--env-id {args.env_id}")
    preset = load_preset(args.preset, overrides, namespace=args.namespace)
    if preset.extra["env_bridge"][0].source == "topics":
        raise PresetError(f"{preset.path} wires a robot (source: topics): it runs with feast-rl"
                          " pipeline, not in process")
    algo = check_algo(preset, args.algo)
    checked_env(preset.env).close()  # an unknown env id fails here, before anything is written
    workers = AUTO if args.workers == 0 else checked_workers(args.workers)
    out = Path(args.out)
    prepare_out(out, resume=args.resume, force=args.force)  # and locks it for this process
    if args.resume:  # every seed's checkpoint read and checked now, before any work
        check_resumable(out, [args.seed + i for i in range(args.seeds)])
    recent: list[int] = []
    bar = _progress(args.episodes * args.seeds)

    def on_episode(b: int, episode: int, length: int, ret: float) -> None:
        recent.append(length)
        del recent[:-100]
        bar.update(1)
        bar.set_postfix_str(f"mean length (last 100 episodes, all seeds) {sum(recent) / len(recent):.1f}",
                            refresh=False)

    extra = {"algo": algo, "target_episodes": args.episodes}
    with StopOnSignal() as stopper:
        result = train_and_save(preset, args.episodes, args.seeds, out, args.save_every,
                                args.resume, lambda r: save_run(out, preset, r, extra),
                                on_workers=lambda n, why: print(
                                    f"feast-rl train: {n} worker processes for the rest: {why}",
                                    file=sys.stderr),
                                native=args.env_batch == "native", on_episode=on_episode,
                                workers=workers, algo=algo, stop=stopper.event)
    bar.close()
    done = min((len(r) for r in result.lengths), default=0)
    if result.interrupted:
        print(f"feast-rl train: stopped by signal {stopper.signum} after {done} episode(s) of every"
              f" seed; wrote the partial run to {out} (continue with --resume)", file=sys.stderr)
    if not done:
        return stopper.exit_code if result.interrupted else 1
    for line in state_warnings(result.states, result.seeds):
        print(f"feast-rl train: warning: {line}", file=sys.stderr)
    m = result.matrix()
    higher = float(result.matrix("return").mean()) > 0
    learning_curves({algo: m}, out / "learning_curve.png",
                    f"{preset.env.env_id}, preset {Path(str(preset.path)).stem}",
                    higher_is_better=higher)
    per_seed = result.per_seed_last_mean(500)
    wrote = "episodes.csv, learning_curve.png" + (", checkpoints/" if result.states else "")
    print(f"{preset.env.env_id}: {len(result.seeds)} seed(s) x {m.shape[1]} episodes in"
          f" {result.seconds:.1f} s ({result.steps / max(result.seconds, 1e-9):,.0f} steps/s);"
          f" mean length last 100: {result.last_mean(100):.1f}, last 500: {result.last_mean(500):.1f}"
          f" (per seed last 500: min {per_seed.min():.1f}, max {per_seed.max():.1f});"
          f" wrote {out}/{wrote}")
    return stopper.exit_code if result.interrupted else 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from . import evaluate_nodes as nodes_ev
    from .experiments import evaluate as ev

    preset = load_preset(args.preset, namespace=args.namespace)
    folder = Path(args.checkpoints)
    robot = preset.extra["env_bridge"][0].source == "topics"
    nodes = ev.node_checkpoints(folder)
    if nodes is not None:  # a feast-rl pipeline run: its learners, through the nodes
        training: dict = {"algo": "proposed", "trained_with": "feast-rl pipeline"}
        args.through_nodes = True
        ns = "" if args.namespace in ("", "/") else args.namespace
        results = nodes_ev.evaluate_pipeline_run(preset, folder, nodes, args.episodes, args.seed, ns)
    elif robot:
        raise PresetError(f"--preset {preset.path} wires a robot: --checkpoints must be a feast-rl"
                          f" pipeline --out folder (checkpoints/clustering.npz, actor_critic.npz);"
                          f" {folder} has none")
    else:
        paths = ev.checkpoints(folder)
        training = ev.trained_with(preset, folder, paths)
        if args.through_nodes:
            results = nodes_ev.evaluate_through_nodes(preset.path, paths, args.episodes, args.seed)
        else:
            results = ev.evaluate_in_process(preset, paths, args.episodes, args.seed)
    out = Path(args.out) if args.out else folder
    out.mkdir(parents=True, exist_ok=True)
    text = ev.write(out, results, {"preset": str(preset.path), "checkpoints": str(args.checkpoints),
                                   "through_nodes": args.through_nodes, "seed": args.seed,
                                   **training})
    print(f"{'the robot' if robot else preset.env.env_id}: greedy episodes, nothing learned"
          f"{' (through the three ROS nodes)' if args.through_nodes else ''}\n{text}"
          f"wrote {out}/evaluation.json, evaluation.md")
    return 0


def cmd_readings(args: argparse.Namespace) -> int:
    from .clitools import checked_workers
    from .experiments.readings import measure

    checked_workers(args.workers)
    measure(args.preset, args.seeds, args.episodes, Path(args.out), workers=args.workers,
            only=args.only)
    print(f"wrote {args.out}/{args.preset}.md")
    return 0


def cmd_pipeline(args: argparse.Namespace) -> int:
    from .pipeline import run_pipeline_cli

    return run_pipeline_cli(args)


def cmd_experiment(args: argparse.Namespace) -> int:
    from .clitools import checked_workers
    from .experiments.suite import EXPERIMENTS, run_experiment

    checked_workers(args.workers or 1)
    names = sorted(EXPERIMENTS) if args.name == "all" else [args.name]
    for name in names:
        md = run_experiment(name, Path(args.out), quick=args.quick, workers=args.workers)
        print(f"wrote {md}")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from .experiments.report import write_report

    path = write_report(Path(args.results), Path(args.out),
                        readme=Path(args.readme) if args.readme else None,
                        readings=Path(args.readings))
    print(f"wrote {path}")
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    from .experiments.tune import tune

    out = Path(args.out)
    st = tune(args.preset, args.trials, episodes=args.episodes, seeds=args.seeds,
              storage=args.storage, study=args.study, out=out, prune=args.prune,
              space_file=args.space, seed=args.seed, progress=not args.no_progress)
    done = [t for t in st.trials if t.value is not None and t.state.name == "COMPLETE"]
    if done:
        print(f"study {st.study_name}: {len(st.trials)} trials, best {st.best_value:.1f}"
              f" (trial {st.best_trial.number}); wrote {out}/best.yaml")
    return 0


def cmd_validate(args: argparse.Namespace) -> int:
    from .clitools import checked_workers
    from .experiments.validate import validate

    checked_workers(args.workers)
    r = validate(args.preset, Path(args.study_dir), top=args.top, seeds=args.seeds, seed=args.seed,
                 test_seed=args.test_seed, episodes=args.episodes, study=args.study,
                 storage=args.storage, workers=args.workers)
    print(f"chosen: {r['chosen']}; {r['reason']}; wrote {args.study_dir}/validation.md")
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    from .experiments.render import render

    print(f"wrote {render(Path(args.source), Path(args.out), tuple(args.dims))}")
    return 0


def cmd_presets(args: argparse.Namespace) -> int:
    for name in preset_names():
        print(name)
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    from .config import to_yaml
    from .dims import describe, gym_names, robot_names

    p = load_preset(args.preset, namespace=args.namespace)
    bridge = p.extra["env_bridge"][0]
    names = robot_names(bridge) if bridge.source == "topics" else None
    dim = len(names) if names else len(p.clustering.obs_low)
    if names is None and dim:
        names = gym_names(p.env.env_id, dim)
    head = [f"# resolved from {p.path}"]
    if dim:
        head.append("# observation dimensions and the bounds eq. 1 maps to [0, 1]:")
        head += [f"#   {line}" for line in describe(names, p.clustering.obs_low,
                                                      p.clustering.obs_high, dim)]
    if bridge.source == "topics":  # the commands the learner chooses from (checked counts)
        adapter = bridge.actions()
        table = getattr(adapter, "table", None)
        head.append(f"# actions per group: {list(adapter.n_actions)} ({adapter.type_name} on"
                    f" {bridge.action_topic})")
        if table is not None:
            head += [f"#   action {i}: " + ", ".join(f"{f} = {v:g}" for f, v in
                                                     zip(adapter.fields, row, strict=True))
                     for i, row in enumerate(table.tolist())]
    print(to_yaml(p, "\n".join(head)), end="")
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse, with a usage error in one line (exit 2) instead of the usage text and a line."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="feast-rl", description=__doc__)
    sub = ap.add_subparsers(dest="command", required=True)

    t = sub.add_parser("train", help="train the proposed agent on a gymnasium env")
    t.add_argument("--preset", default="cart_pole", help="preset name in config/ or a YAML path")
    t.add_argument("--episodes", type=bounded_int(1, MAX_EPISODES), default=1000)
    t.add_argument("--seeds", type=bounded_int(1, MAX_SEEDS), default=1,
                   help="independent runs, batched in one process")
    t.add_argument("--seed", type=bounded_int(0, 2**31 - MAX_SEEDS - 1), default=0,
                   help="first seed; runs use seed .. seed+seeds-1")
    t.add_argument("--env-id", default=None, help="override the preset's environment")
    t.add_argument("--algo", choices=("proposed", "tac", "ppo", "random"), default=None,
                   help="default: the preset's own (a 'tac' or 'ppo' section makes it that baseline,"
                        " else the proposed agent); random: the random agent on the preset's env")
    t.add_argument("--env-batch", choices=("list", "native"), default="list",
                   help="list (default): one env per seed, so seed s gives the episodes of a single"
                        " run with seed s; native: gymnasium's own vectorized env where one exists"
                        " (its episodes depend on the batch size)")
    t.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                   help="override a preset value, e.g. clustering.eta_td=0.05")
    t.add_argument("--out", default="runs/train", help="output directory")
    t.add_argument("--resume", action="store_true", help="continue from OUT/checkpoints/;"
                   " --episodes is the total per seed")
    t.add_argument("--force", action="store_true", help="replace a run already in OUT")
    t.add_argument("--namespace", default="/", type=namespace_arg, help="the namespace whose"
                   " sections of the preset apply (as the nodes read it under -r __ns:=...)")
    t.add_argument("--workers", type=bounded_int(0, 256), default=0,
                   help="processes sharing the seeds, at most what the machine's cores and free"
                        " memory hold (~250 MB each). 0 (default): the first stretch of episodes"
                        " runs in this process, which measures its speed; the rest is shared by as"
                        " many workers as finish it soonest given a worker's measured start-up"
                        " (kept in ~/.cache/feast_rl_ros), else one process; without stretches"
                        " (--save-every 0, --algo tac/random, --env-batch native) one process,"
                        " and for PPO one per seed")
    t.add_argument("--save-every", type=bounded_float(0.0, 86_400.0), default=SAVE_EVERY,
                   metavar="SECONDS", help="save the checkpoints, episodes.csv and run.json about"
                   f" this often (default {SAVE_EVERY:g}; 0: only at the end), each seed at an"
                   " episode boundary, so a kill loses at most that much and --resume continues"
                   " with the same episodes as an uninterrupted run")
    t.set_defaults(func=cmd_train)

    ev = sub.add_parser("evaluate", help="greedy episodes from saved agents, nothing learned (mean"
                        " and std of the return per seed, as Stable-Baselines3's evaluate_policy)")
    ev.add_argument("--preset", default="cart_pole", help="the preset the agents were trained with")
    ev.add_argument("--checkpoints", required=True, help="a feast-rl train --out folder (its"
                    " checkpoints/seed_<s>.npz), or a feast-rl pipeline --out folder (the"
                    " learners' checkpoints/clustering.npz and actor_critic.npz: played through"
                    " the nodes, on the robot for a robot preset)")
    ev.add_argument("--episodes", type=bounded_int(1, MAX_EPISODES), default=10)
    ev.add_argument("--seed", type=bounded_int(0, 2**31 - MAX_SEEDS - 1), default=None,
                    help="first seed of the evaluation envs (default: each agent's seed + 100000)")
    ev.add_argument("--through-nodes", action="store_true", help="play them through the three ROS"
                    " nodes (lock-step, learning: false)")
    ev.add_argument("--namespace", default="/", type=namespace_arg)
    ev.add_argument("--out", default=None, help="where evaluation.json goes (default: --checkpoints)")
    ev.set_defaults(func=cmd_evaluate)

    r = sub.add_parser("readings", help="measure the readings of the paper's open points on a preset"
                       " (resumable)")
    r.add_argument("--preset", default="cart_pole")
    r.add_argument("--seeds", type=int, default=5)
    r.add_argument("--episodes", type=int, default=1000)
    r.add_argument("--workers", type=bounded_int(1, 256), default=1)
    r.add_argument("--only", nargs="*", help="variant names to run (default: all)")
    r.add_argument("--out", default="docs/readings")
    r.set_defaults(func=cmd_readings)

    pl = sub.add_parser("pipeline", help="run the three ROS 2 nodes as separate processes (lock-step)"
                        " and write the same episodes.csv and learning curve as train")
    pl.add_argument("--preset", default="cart_pole", help="preset name in config/ or a YAML path")
    pl.add_argument("--episodes", type=bounded_int(1, MAX_EPISODES), default=300)
    pl.add_argument("--seed", type=bounded_int(0, 2**31 - 1), default=0,
                    help="seed of every node (as train --seed)")
    pl.add_argument("--out", default="runs/pipeline", help="output directory")
    pl.add_argument("--set", action="append", metavar="NODE.KEY=VALUE",
                    help="a node parameter, e.g. clustering.eta=0.002 or env_bridge.action_timeout=5.0")
    pl.add_argument("--domain-id", type=int, default=None,
                    help="ROS domain of the nodes (default: ROS_DOMAIN_ID when it is set, as beside"
                    " a running robot; else a free one derived from the pid, 1..232)")
    pl.add_argument("--quiet", action="store_true", help="no progress bar; only warnings and errors")
    pl.add_argument("--namespace", default="", type=namespace_arg, help="run the three nodes in"
                    " this namespace (several agents side by side on one domain)")
    pl.add_argument("--force", action="store_true", help="replace a run already in OUT")
    pl.add_argument("--composed", action="store_true", help="the three nodes in one process on one"
                    " executor (feast_rl_ros.nodes.composed: the same nodes and topics; less CPU"
                    " and latency up to ~200 Hz, a lower ceiling above); default: three processes")
    pl.set_defaults(func=cmd_pipeline)

    e = sub.add_parser("experiment", help="run one of the paper's experiments (resumable)")
    e.add_argument("name", help="presets, curves, states, ablation_cart_pole, ablation_acrobot,"
                   " td_modulation, td_readings, readings_screen, toy, compute, or all")
    e.add_argument("--quick", action="store_true", help="few seeds and episodes (the test suite's)")
    e.add_argument("--workers", type=bounded_int(1, 256), default=None,
                   help="processes per run (default 2)")
    e.add_argument("--out", default="results")
    e.set_defaults(func=cmd_experiment)
    rp = sub.add_parser("report", help="assemble docs/results.md from the experiments' results")
    rp.add_argument("--results", default="results")
    rp.add_argument("--out", default="docs/results.md")
    rp.add_argument("--readme", default="README.md", help="update its generated blocks ('' = no)")
    rp.add_argument("--readings", default="docs/readings", help="feast-rl readings' output folder")
    rp.set_defaults(func=cmd_report)

    tu = sub.add_parser("tune", help="Optuna TPE search over config/tune_<preset>.yaml")
    tu.add_argument("--preset", default="cart_pole")
    tu.add_argument("--trials", type=int, default=20, help="trials run by this process")
    tu.add_argument("--episodes", type=int, default=1000)
    tu.add_argument("--seeds", type=int, default=3, help="seeds per trial")
    tu.add_argument("--seed", type=int, default=0, help="first seed of every trial")
    tu.add_argument("--storage", default=None, help="Optuna storage URL (default: SQLite in --out;"
                    " a PostgreSQL URL lets several processes share the study)")
    tu.add_argument("--study", default=None, help="study name (default: feast_<preset>)")
    tu.add_argument("--space", default=None, help="search-space YAML (default: config/tune_<preset>.yaml)")
    tu.add_argument("--prune", action="store_true", help="median pruner on the running mean")
    tu.add_argument("--no-progress", action="store_true")
    tu.add_argument("--out", default="runs/tune")
    tu.set_defaults(func=cmd_tune)

    va = sub.add_parser("validate", help="re-run a study's best trials on unseen seeds and test the"
                        " choice against the base preset (writes validated.yaml)")
    va.add_argument("--preset", default="cart_pole")
    va.add_argument("--study-dir", required=True, help="the tune --out folder (study.db)")
    va.add_argument("--top", type=int, default=10, help="how many of the best trials to re-run")
    va.add_argument("--seeds", type=int, default=10, help="seeds of validation and of test")
    va.add_argument("--seed", type=int, default=10, help="first validation seed")
    va.add_argument("--test-seed", type=int, default=20, help="first test seed")
    va.add_argument("--episodes", type=int, default=1000)
    va.add_argument("--study", default=None)
    va.add_argument("--storage", default=None)
    va.add_argument("--workers", type=bounded_int(1, 256), default=2)
    va.set_defaults(func=cmd_validate)

    rd = sub.add_parser("render", help="PNG of the first clustering layer from a checkpoint (.npz) or"
                        " a clustering_state message (JSON)")
    rd.add_argument("source")
    rd.add_argument("--dims", type=int, nargs=2, default=[0, 2], help="two input dimensions to draw")
    rd.add_argument("--out", default="clusters.png")
    rd.set_defaults(func=cmd_render)

    p = sub.add_parser("presets", help="list the preset names")
    p.set_defaults(func=cmd_presets)
    s = sub.add_parser("show", help="print a preset with every default filled in, and its"
                       " observation dimensions by name beside their bounds")
    s.add_argument("preset")
    s.add_argument("--namespace", default="/", type=namespace_arg,
                   help="the namespace whose sections apply")
    s.set_defaults(func=cmd_show)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (PresetError, CheckpointError, ValueError, OSError) as exc:
        print(f"feast-rl: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("feast-rl: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
