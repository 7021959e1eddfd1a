"""Issue 16's careless and hostile input against real processes: each refusal is one line on
stderr, exit code 2, no traceback, within 2 s of the command's start-up and under 500 MB."""

from __future__ import annotations

import json
import os
import shutil

import numpy as np
import pytest

from feast_rl_ros.config import load_preset
from feast_rl_ros.core import checkpoint as ck
from feast_rl_ros.experiments.runner import train
from feast_rl_ros.experiments.store import save_run
from test.rosutil import measure
from test.unit.test_checkpoint import zip_bomb

LIMIT_S, LIMIT_MB = 2.0, 500.0


def refused(args: list[str], fragment: str, module: str = "feast_rl_ros.cli", **kw) -> None:
    m = measure(module, args, timeout=120, **kw)
    print(f"{' '.join(args)[:90]}: exit {m.returncode} in {m.own_seconds:.2f} s after start-up"
          f" ({m.seconds:.2f} s in all), peak {m.peak_mb:.0f} MB")
    m.one_line_refusal(fragment)
    assert m.own_seconds < LIMIT_S, m
    assert m.peak_mb < LIMIT_MB, m


def preset(tmp_path, body: str, name: str = "p.yaml"):
    f = tmp_path / name
    f.write_text(body)
    return str(f)


SECTION = "/**/clustering:\n  ros__parameters:\n    eta: 0.001\n"


@pytest.mark.parametrize("body, fragment", [
    # backtracking: 24 stars used to take 39 s in the section-key match
    ("/" + "*" * 24 + "x:\n  ros__parameters:\n    eta: 0.001\n" + "#" * 2500 + "\n",
     "applies to none of the nodes"),
    (SECTION + SECTION, "section '/**/clustering' given twice (lines 1 and 4)"),
    ("/**/clustering:\n  ros__parameters:\n    eta: 0.001\n    eta: 0.002\n",
     "section '/**/clustering': key 'eta' given twice (lines 3 and 4)"),
    ("".join(f"/n{i}/clustering:\n  ros__parameters: {{eta: 0.1}}\n" for i in range(20_000)),
     "988,890 bytes; a parameter file (YAML) may have at most 32,768"),  # 20,000 sections: 13 s
])
def test_hostile_presets(tmp_path, body, fragment):
    refused(["show", preset(tmp_path, body)], fragment)


@pytest.mark.parametrize("kind", ["directory", "fifo", "loop"])
def test_a_preset_path_that_is_no_file_says_what_it_is(tmp_path, kind):
    path = tmp_path / "p.yaml"
    {"directory": path.mkdir, "fifo": lambda: os.mkfifo(path),
     "loop": lambda: path.symlink_to(path)}[kind]()
    what = {"directory": "is a directory", "fifo": "is a FIFO (named pipe)",
            "loop": "is a symlink loop"}[kind]
    refused(["train", "--preset", str(path), "--out", str(tmp_path / "o")], what)


def test_set_errors_name_the_option_not_the_file(tmp_path):
    refused(["train", "--set", "clustering.obs_low=[0.0]", "--out", str(tmp_path / "o")],
            "error: --set clustering.obs_low=[0.0]")


@pytest.mark.parametrize("args, fragment", [
    (["pipeline", "--namespace", "9ns"], "'9ns': the name '9ns' starts with a digit"),
    (["pipeline", "--namespace", "a/../b"], "'..' is not a name"),
    (["train", "--namespace", "a//b"], "has an empty name"),
    (["train", "--workers", "64", "--seeds", "64"], "--workers 64: this machine holds at most"),
    (["tune", "--storage", "foo://x"], "--storage foo://x: not a storage this takes"),
    (["tune", "--storage", "postgresql://nobody:secret@127.0.0.1:1/x"],
     "--storage postgresql+psycopg2://nobody:***@127.0.0.1:1/x: cannot connect"),
])
def test_bad_options(tmp_path, args, fragment):
    if "postgresql" in " ".join(args):
        pytest.importorskip("psycopg2")
    refused([*args, "--out", str(tmp_path / "o")], fragment)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A finished run of 5 CartPole episodes (seed 0), as feast-rl train writes it."""
    out = tmp_path_factory.mktemp("run")
    p = load_preset("cart_pole")
    save_run(out, p, train(p, 5, 1), {"algo": "proposed"})
    return out


def _bomb(path):
    zip_bomb(path, 2_500_000_000)  # a 2.4 MB file of a 2.5 GB member


def _extended(path):
    arrays, meta = ck.load_arrays(path)
    ck.save_arrays(path, arrays, {**meta, "lengths": meta["lengths"] + [200_000] * 5,
                                  "returns": meta["returns"] + [1.0] * 5})  # a fitting checksum


def _deep(path):
    arrays, meta = ck.load_arrays(path)
    text = json.dumps(meta)[:-1] + ', "x": ' + "[" * 100_000 + "]" * 100_000 + "}"
    np.savez(path, **arrays, __meta__=np.array(text))


@pytest.mark.parametrize("forge, fragment", [
    (_bomb, "unpacked; a checkpoint may hold at most"),
    (_extended, "'lengths' lists 10 episodes where the agent has learned 5"),
    (_deep, "corrupted metadata (RecursionError"),
])
def test_resume_from_a_forged_checkpoint(tmp_path, run_dir, forge, fragment):
    out = tmp_path / "run"
    shutil.copytree(run_dir, out)
    forge(out / "checkpoints" / "seed_0.npz")
    for p in (out / "checkpoints").glob("*.prev.npz"):
        p.unlink()  # else the previous good file is used instead, as it should be
    before = {p.name: p.read_bytes() for p in out.rglob("*") if p.is_file() and p.name != ".lock"}
    refused(["train", "--resume", "--episodes", "10", "--out", str(out)], fragment)
    assert {p.name: p.read_bytes() for p in out.rglob("*")
            if p.is_file() and p.name != ".lock"} == before  # the run stays as it was


def test_evaluate_with_a_preset_of_another_algorithm(run_dir):
    refused(["evaluate", "--preset", "ppo_acrobot", "--checkpoints", str(run_dir)],
            "is a preset of the ppo agent; the checkpoints in")


@pytest.mark.parametrize("kind", ["/dev/zero", "fifo"])
def test_a_node_given_a_params_file_that_is_no_file_stops_at_once(tmp_path, kind):
    pytest.importorskip("rclpy")
    from test.rosutil import domain_id, ros_env

    path = kind
    if kind == "fifo":
        path = str(tmp_path / "params.yaml")
        os.mkfifo(path)  # opening it for reading would wait for a writer for ever
    what = "is a character device" if kind == "/dev/zero" else "is a FIFO (named pipe)"
    refused(["--ros-args", "--params-file", path], f"[FATAL] {path}: {what}",
            module="feast_rl_ros.nodes.clustering", env=ros_env(tmp_path, domain_id()))


def test_the_limits_can_fail():
    """The measure sees a child's own memory and time: one that takes 600 MB and 2.1 s fails."""
    hog = measure_code("import numpy as np, time\n\ndef main():\n"
                       "    a = np.ones(600 * 2**20 // 8)\n    time.sleep(2.1)\n    return int(a[0]) - 1")
    assert hog.returncode == 0 and hog.peak_mb > LIMIT_MB and hog.own_seconds > LIMIT_S, hog


def measure_code(code: str):
    """:func:`measure` of a ``-c`` program (through a module that runs it)."""
    import tempfile
    from pathlib import Path

    d = Path(tempfile.mkdtemp(prefix="hog_"))
    (d / "hog_module.py").write_text(code + "\n")
    env = {**os.environ, "PYTHONPATH": f"{d}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    try:
        return measure("hog_module", [], env=env)
    finally:
        shutil.rmtree(d, ignore_errors=True)



@pytest.mark.parametrize("value", ["abc", "300", "-1"])
def test_an_invalid_ros_domain_id_is_one_line(tmp_path, value):
    """`feast-rl pipeline` runs on ROS_DOMAIN_ID when it is set (beside a running robot); one
    that is no domain is said before anything starts."""
    refused(["pipeline", "--preset", "cart_pole", "--episodes", "1", "--out", str(tmp_path / "o")],
            f"ROS_DOMAIN_ID='{value}': a domain is an integer in 0..232",
            env={**os.environ, "ROS_DOMAIN_ID": value})
