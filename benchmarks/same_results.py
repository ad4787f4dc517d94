"""Same seed and config, same numbers: train tiny runs of every method with this tree's code and
with an earlier commit's, and compare their ``checkpoints.csv`` byte for byte.

A refactoring of the experiment layer must not change what a run computes. This trains the
primitives and one run of each method on both code versions, each in its own results folder
(its own process, ``PYTHONPATH`` pointing at that version), then diffs the records:

    python benchmarks/same_results.py --ref b5765e6
    python benchmarks/same_results.py --ref b5765e6 --methods ddpg-her,dmf3-mgr \
        --set learner=compiled --set net_arch=256,256 --set batch_size=256

``--set`` options follow the tiny budget's own, so they can also restore the real sizes (the
compiled learner, quick's networks and batch) for code whose numbers depend on them.

Both versions run on this machine, so CPU differences cannot explain a mismatch.
"""

from __future__ import annotations

import argparse
import difflib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
METHODS = ("ddpg-her", "ddpg-her-mgr", "tl", "tl-mgr", "dmf2", "dmf3-mgr")
TINY = ["epoch_steps=2", "eval_episodes=2", "primitive_steps=400", "learning_starts=50",
        "updates_per_cycle=4", "net_arch=32,32", "batch_size=32", "buffer_size=5000"]

TRAIN = """
import json, sys
from pathlib import Path
import dmfbench
# Decided by the checkout's own layout: an editable install of another checkout would answer
# an import of a subpackage this one lacks, so trying the import cannot tell.
if (Path(dmfbench.__file__).parent / "experiments").is_dir():
    from dmfbench.experiments.runs import execute
    from dmfbench.experiments.spec import make_spec
else:  # the flat layout of commits before the wings (2026-12-18)
    from dmfbench.runs import execute, make_spec
results, methods, options = Path(sys.argv[1]), sys.argv[2].split(","), sys.argv[3:]
out = {}
for method in methods:
    folder, _ = execute(make_spec(method, "push", "env-2", 0, "smoke", options), results,
                        log=lambda _: None)
    out[method] = (folder / "checkpoints.csv").read_text()
print(json.dumps(out))
"""


def train(code: Path, results: Path, methods: list[str], options: list[str]
          ) -> dict[str, str]:
    """Train ``methods`` with the package in ``code``; their checkpoints.csv by method."""
    env = {**os.environ, "PYTHONPATH": str(code)}
    done = subprocess.run([sys.executable, "-c", TRAIN, str(results), ",".join(methods), *TINY,
                           *options],
                          env=env, cwd=results.parent, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"training with {code} failed:\n{done.stderr[-2000:]}")
    return dict(json.loads(done.stdout.strip().splitlines()[-1]))


def _trained_rows(csv: str) -> list[str]:
    """The header and the rows of trained checkpoints: commits since 2026-12-18 also evaluate
    the policy before any update (label 0), which changes no later row."""
    return [line for line in csv.splitlines() if not line.startswith("0,")]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ref", required=True, help="the commit to compare with, e.g. HEAD~5")
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a config option after the tiny budget's (repeatable)")
    args = parser.parse_args(argv)
    methods = [m for m in args.methods.split(",") if m]
    with tempfile.TemporaryDirectory(prefix="dmfbench-same-") as tmp:
        old = Path(tmp) / "ref"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(old),
                        args.ref], check=True, capture_output=True)
        try:
            before = train(old, Path(tmp) / "results-ref", methods, args.set)
            after = train(ROOT, Path(tmp) / "results-now", methods, args.set)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old)],
                           check=False, capture_output=True)
    same = [m for m in methods if _trained_rows(before[m]) == _trained_rows(after[m])]
    for method in methods:
        note = "" if before[method] == after[method] else " (checkpoint 0 added or dropped)"
        print(f"{method:<14} {'identical' + note if method in same else 'DIFFERENT'}")
        if method not in same:
            print("".join(difflib.unified_diff(before[method].splitlines(True),
                                               after[method].splitlines(True),
                                               args.ref, "this tree")), end="")
    print(f"{len(same)}/{len(methods)} methods give byte-identical trained checkpoints "
          f"({args.ref} vs this tree)")
    return 0 if len(same) == len(methods) else 1


if __name__ == "__main__":
    raise SystemExit(main())
