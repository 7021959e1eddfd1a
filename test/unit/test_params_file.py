"""The one reader of parameter files (issue 16): what it refuses, how fast, and that matching
section keys without backtracking still gives rcl's answers."""

from __future__ import annotations

import os
import random
import re
import threading
import time

import pytest

from feast_rl_ros import params_file as pf
from feast_rl_ros.config import PresetError, load_preset, resolve_preset, set_overrides


def _regex_applies(key: str, fqn: str) -> bool:
    """The matcher before issue 16 (a regular expression per key): right, but it backtracks."""
    out = ""
    for t in [t for t in key.strip("/").split("/") if t]:
        out += "(?:/[^/]+)*" if t == "**" else "/" + "[^/]*".join(re.escape(p) for p in t.split("*"))
    return re.fullmatch(out or "/", fqn) is not None


def test_section_keys_match_as_before_on_random_keys():
    rng = random.Random(16)
    names = ["a", "b", "ab", "clustering", "c"]
    for _ in range(3000):
        key = "/" + "/".join(rng.choice(["**", "*", "a*", "*b", "a", "b*b", "c*", "clus*ing", "*a*"])
                             for _ in range(rng.randint(0, 4)))
        fqn = "/" + "/".join(rng.choice(names) for _ in range(rng.randint(1, 4)))
        assert pf.applies(key, fqn) == _regex_applies(key, fqn), (key, fqn)


@pytest.mark.parametrize("key", ["/" + "*" * 24 + "x", "/" + "*a" * 500 + "b", "/**" * 300 + "/x"])
def test_many_stars_are_matched_in_linear_time(key):
    t0 = time.monotonic()
    for ns in ("", "/" + "a" * 200, "/a/b/c/d/e/f/g/h/i/j"):
        assert not pf.applies(key, f"{ns}/clustering")
    assert time.monotonic() - t0 < 0.5


def write(tmp_path, body: str, name: str = "p.yaml"):
    f = tmp_path / name
    f.write_text(body)
    return f


SECTION = "/**/clustering:\n  ros__parameters:\n    eta: 0.001\n"


@pytest.mark.parametrize("body, fragment", [
    (SECTION + "/**/env_bridge:\n  ros__parameters: {seed: 1}\n" + SECTION,
     "section '/**/clustering' given twice (lines 1 and 6)"),
    ("/**/clustering:\n  ros__parameters:\n    eta: 0.001\n    gamma: 0.9\n    eta: 0.002\n",
     "section '/**/clustering': key 'eta' given twice (lines 3 and 5)"),
    ("clustering:\n  ros__parameters: {eta: 0.001}\n/clustering:\n  ros__parameters: {eta: 0.1}\n",
     "sections 'clustering' and '/clustering' are for the same node name"),
    ("/**/clustering:\n  ros__parameters:\n    <<: {eta: 0.1}\n", "merge keys (<<) are not accepted"),
    ("".join(f"/n{i}/clustering:\n  ros__parameters: {{}}\n" for i in range(300)),
     "more than 256 sections"),
    ("{" + ", ".join(f"/n{i}/clustering: {{ros__parameters: {{}}}}" for i in range(300)) + "}",
     "more than 256 sections"),
    ("? /" + "x" * 1999 + "\n: {ros__parameters: {}}\n", "2,000 characters; at most 1024"),
])
def test_duplicates_and_oversized_files_are_refused_with_file_section_and_key(tmp_path, body,
                                                                              fragment):
    f = write(tmp_path, body)
    with pytest.raises(pf.ParamsFileError) as err:
        pf.read_file(f)
    assert str(err.value).startswith(f"{f}: ") and fragment in str(err.value), err.value


def test_a_file_at_the_size_limit_is_refused_from_its_size(tmp_path):
    f = write(tmp_path, "# " + "x" * pf.MAX_BYTES + "\n")
    t0 = time.monotonic()
    with pytest.raises(pf.ParamsFileError, match="may have at most"):
        pf.read_file(f)
    assert time.monotonic() - t0 < 0.5
    # the largest file it reads is parsed well within the time a refusal may take
    body = "".join(f"/n{i}/clustering:\n  ros__parameters: {{eta: 0.1}}\n" for i in range(2000))
    f = write(tmp_path, body[:pf.MAX_BYTES - 100].rsplit("\n/n", 1)[0] + "\n")
    t0 = time.monotonic()
    with pytest.raises(pf.ParamsFileError, match="more than 256 sections; a parameter file may"):
        pf.read_file(f)
    assert time.monotonic() - t0 < 2.0


def _fifo(tmp_path):
    path = tmp_path / "fifo.yaml"
    os.mkfifo(path)
    return path


def _loop(tmp_path):
    path = tmp_path / "loop.yaml"
    path.symlink_to(path)
    return path


def _directory(tmp_path):
    path = tmp_path / "dir.yaml"
    path.mkdir()
    return path


@pytest.mark.parametrize("make, what", [
    (lambda tmp: "/dev/zero", "is a character device, not a regular file"),
    (_fifo, "is a FIFO (named pipe), not a regular file"),
    (_loop, "is a symlink loop"),
    (_directory, "is a directory, not a regular file"),
    (lambda tmp: tmp / "none.yaml", "does not exist"),
])
def test_only_regular_files_are_read_and_the_refusal_says_what_the_path_is(tmp_path, make, what):
    path = make(tmp_path)
    done: list[BaseException] = []

    def read() -> None:  # a FIFO would block an open for reading: never opened, never waited on
        try:
            pf.read_file(path)
        except BaseException as exc:
            done.append(exc)

    t = threading.Thread(target=read, daemon=True)
    t.start()
    t.join(2.0)
    assert done, f"read_file({path}) still running after 2 s"
    assert isinstance(done[0], pf.ParamsFileError) and what in str(done[0]), done[0]
    with pytest.raises(PresetError, match=re.escape(what)):
        resolve_preset(path)


def test_set_accepts_what_a_file_accepts_and_its_errors_name_the_option():
    p = load_preset("cart_pole", set_overrides(["env_bridge.use_sim_time=true",
                                                "clustering.qos_overrides./x.depth=5"]))
    assert p.env.env_id == "CartPole-v1"  # rclpy's own parameters pass, as in a file
    with pytest.raises(PresetError) as err:
        load_preset("cart_pole", set_overrides(["clustering.obs_low=[0.0]"]))
    text = str(err.value)
    assert text.startswith("--set clustering.obs_low=[0.0]") and "'obs_high' has 4" in text, text
    with pytest.raises(PresetError, match=r"^--set clustering.eta=-1: 'eta' must be >= 0"):
        load_preset("cart_pole", set_overrides(["clustering.eta=-1"]))
