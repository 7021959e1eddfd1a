"""Run tests again and again with CPU hogs beside them, and count: a flaky test is a bug.

Each round runs the selected tests once in a fresh pytest process (``-p no:cacheprovider``,
each its own ROS domain as always) while ``--hogs`` busy processes keep the cores loaded; the
result per test and round is kept in ``--out`` (JSON lines), so a long loop can be stopped and
resumed (``--resume`` counts the rounds already there).  At the end one line per test: passed
of rounds, and the rounds it failed in (their pytest output is kept beside ``--out``).

    python bench/tools/loop_tests.py --rounds 50 --hogs 2 [--out results/loop_tests.jsonl]
        [--resume] [TEST ...]   (default: test/system/test_robot.py)

(In ``bench/tools/``: ``./run.sh bench`` runs ``bench/*.py``, not this hour-long loop.)
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DEFAULT = ["test/system/test_robot.py"]


def hogs(n: int) -> list[subprocess.Popen]:
    """``n`` processes that each keep a core busy."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def one_round(tests: list[str], log: Path) -> dict[str, str]:
    """The tests once: {test id: passed|failed|error|skipped}, from pytest's own report."""
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-rA",
                           *tests], cwd=ROOT, capture_output=True, text=True)
    log.write_text(proc.stdout + proc.stderr)
    out: dict[str, str] = {}
    for line in proc.stdout.splitlines():
        for word in ("PASSED", "FAILED", "ERROR", "SKIPPED"):
            if line.startswith(word + " "):
                out[line.split(" ", 1)[1].split(" - ")[0].strip()] = word.lower()
    if not out:
        out["<collection>"] = f"error (exit {proc.returncode})"
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("tests", nargs="*", default=DEFAULT)
    ap.add_argument("--rounds", type=int, default=50)
    ap.add_argument("--hogs", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "results" / "loop_tests.jsonl"))
    ap.add_argument("--resume", action="store_true", help="count the rounds already in --out")
    args = ap.parse_args()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    rows = [json.loads(x) for x in out.read_text().splitlines() if x.strip()] \
        if args.resume and out.exists() else []
    if not args.resume:
        out.write_text("")
    busy = hogs(args.hogs)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # a stopped loop stops its hogs too
    try:
        for r in range(len(rows), args.rounds):
            t0 = time.monotonic()
            res = one_round(args.tests, out.with_name(f"{out.stem}.round{r}.log"))
            row = {"round": r, "seconds": round(time.monotonic() - t0, 1), "hogs": args.hogs,
                   "load": round(os.getloadavg()[0], 1), "results": res}
            rows.append(row)
            with out.open("a") as fh:
                fh.write(json.dumps(row) + "\n")
            bad = {k: v for k, v in res.items() if v != "passed"}
            print(f"round {r + 1}/{args.rounds}: {len(res) - len(bad)} of {len(res)} passed in"
                  f" {row['seconds']:.0f} s (load {row['load']})" + (f"; {bad}" if bad else ""),
                  flush=True)
            if not bad:
                out.with_name(f"{out.stem}.round{r}.log").unlink(missing_ok=True)
    finally:
        for h in busy:
            h.kill()
    if len(rows) < args.rounds:
        print(f"stopped after {len(rows)} of {args.rounds} rounds (--resume goes on)")
    passed: Counter[str] = Counter()
    seen: Counter[str] = Counter()
    failed_in: dict[str, list[int]] = {}
    for row in rows:
        for test, verdict in row["results"].items():
            seen[test] += 1
            if verdict == "passed":
                passed[test] += 1
            else:
                failed_in.setdefault(test, []).append(row["round"])
    print(f"{len(rows)} rounds with {args.hogs} CPU hogs:")
    for test in sorted(seen):
        rounds = f"; failed in rounds {failed_in[test]}" if test in failed_in else ""
        print(f"  {passed[test]} of {seen[test]} passed: {test}{rounds}")
    return 0 if not failed_in else 1


if __name__ == "__main__":
    raise SystemExit(main())
