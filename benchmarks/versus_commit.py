"""Is this tree faster than an earlier commit on this CPU? One method's env steps per second with
an earlier commit's code and with this tree's, in the same run, taking turns:

    python benchmarks/versus_commit.py --ref a0c808d --method dmf3-mgr --learners default,jax

A speed-up measured against figures from another day or another machine mixes the code's
change with the machine's (the cores of a virtual machine drift by 10% between minutes, and
CPUs differ by more). Here every round times the commit's path, this tree's paths and plain
SB3, each in a fresh process pinned to one core, back to back; the ratio this tree / commit is
taken within each round and its median over the rounds is the answer. The commit runs its own
``benchmarks/throughput.py`` (``measure_dmfbench``, whose signature has not changed since the
first measurements) with its own package on ``PYTHONPATH``, at its defaults: ``--set`` options
apply to this tree's paths only, since an earlier commit may not know them.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent

CHILD = """
import json, os, sys
tree, what, profile, steps, method, overrides = sys.argv[1:7]
os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})  # one core, every thread it starts
sys.path.insert(0, os.path.join(tree, "benchmarks"))
import throughput
if what == "plain-sb3":
    result = throughput.measure_plain_sb3(profile, int(steps))
else:
    result = throughput.measure_dmfbench(profile, int(steps), method, json.loads(overrides) or None)
print(json.dumps({"steps_per_s": result["steps_per_s"]}))
"""


def time_path(tree: Path, what: str, profile: str, steps: int, method: str,
              overrides: dict[str, Any], scratch: Path) -> float:
    """Env steps per second of one path, in its own process with ``tree``'s package. Its temp
    files go to a folder of the benchmark's own (TMPDIR), removed with it: an older commit
    may leave SB3's logger folders and untrained primitives behind."""
    env = {**os.environ, "PYTHONPATH": str(tree), "TMPDIR": str(scratch)}
    done = subprocess.run([sys.executable, "-c", CHILD, str(tree), what, profile, str(steps),
                           method, json.dumps(overrides)],
                          env=env, cwd=tree, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"timing {what} {method} with {tree} failed:\n{done.stderr[-2000:]}")
    return float(json.loads(done.stdout.strip().splitlines()[-1])["steps_per_s"])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ref", required=True, help="the commit to compare with, e.g. a0c808d")
    parser.add_argument("--method", default="dmf3-mgr")
    parser.add_argument("--profile", default="quick", choices=["smoke", "quick", "paper"])
    parser.add_argument("--steps", type=int, default=1000, help="timed env steps per path")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--learners", default="default", metavar="LIST",
                        help="this tree's learners to time (default: what learner=auto picks)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a config option for this tree's paths (repeatable)")
    parser.add_argument("--append", type=Path, default=None, help="Markdown file to append to")
    args = parser.parse_args(argv)
    if args.rounds < 1 or args.steps < 1:
        parser.error("--rounds and --steps must be at least 1")
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import throughput  # benchmarks/ is not a package

    overrides = throughput.parse_set(args.set, parser)
    learners = [name.strip() for name in args.learners.split(",") if name.strip()]
    valid = ("default", "eager", "compiled", "jax")
    if not learners or any(name not in valid for name in learners):
        parser.error(f"--learners {args.learners!r}: valid learners are {', '.join(valid)}")
    paths = ["plain SB3", f"{args.ref}", *(f"this tree, {name}" for name in learners)]
    rows: dict[str, list[float]] = {path: [] for path in paths}
    with tempfile.TemporaryDirectory(prefix="dmfbench-versus-") as tmp:
        scratch = Path(tmp) / "scratch"
        scratch.mkdir()
        old = Path(tmp) / "ref"
        added = subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach",
                                str(old), args.ref], capture_output=True, text=True, check=False)
        if added.returncode != 0:
            parser.error(f"--ref {args.ref!r}: not a commit of this repository "
                         f"({added.stderr.strip().splitlines()[-1] if added.stderr else 'git'})")
        try:
            for round_ in range(args.rounds):
                rows["plain SB3"].append(time_path(ROOT, "plain-sb3", args.profile, args.steps,
                                                   args.method, {}, scratch))
                rows[args.ref].append(time_path(old, "dmfbench", args.profile, args.steps,
                                                args.method, {}, scratch))
                for name in learners:
                    chosen = overrides if name == "default" else {**overrides, "learner": name}
                    rows[f"this tree, {name}"].append(time_path(
                        ROOT, "dmfbench", args.profile, args.steps, args.method, chosen, scratch))
                print(f"round {round_ + 1}/{args.rounds}: "
                      + ", ".join(f"{path} {rows[path][-1]:.1f}" for path in paths),
                      file=sys.stderr, flush=True)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old)],
                           check=False, capture_output=True)
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                          capture_output=True, text=True, check=False).stdout.strip()
    lines = [f"`{args.method}`, {args.profile} profile, {args.ref} against this tree "
             f"(HEAD {head or 'unknown'}{', ' + ' '.join(args.set) if args.set else ''}): "
             f"{args.steps} timed env steps a path, {args.rounds} rounds, each path in its own "
             f"process pinned to one core. {throughput.versions_text(throughput.versions())}",
             "",
             f"| path | env steps/s, by round | median / {args.ref} | median / plain SB3 |",
             "|---|---|---|---|"]
    for path in paths:
        own = rows[path]
        to_ref = statistics.median(a / b for a, b in zip(own, rows[args.ref], strict=True))
        to_sb3 = statistics.median(a / b for a, b in zip(own, rows["plain SB3"], strict=True))
        lines.append(f"| {path} | {' / '.join(f'{v:.1f}' for v in own)} | {to_ref:.2f}x "
                     f"| {to_sb3:.2f}x |")
    throughput.emit(lines, args.append)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
