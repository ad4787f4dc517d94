"""Where a training env step goes: each part of a dmfbench run's env step timed around its call.

    python benchmarks/step_parts.py --profile quick --methods dmf3-mgr,ddpg-her-mgr --learner jax

Each method trains on push p1 in this process, pinned to one core with 1 torch thread (as
``throughput.py`` builds it), past its warm-up; then ``--steps`` env steps are timed with a
clock around the policy's ``actor_output`` (acting), the vector env's ``step`` (MuJoCo's
substeps and the env's Python), the training cycle (``train``: its batches, their features and
the updates) and the buffer's ``add``; what is left is SB3's loop, callbacks and exploration
noise. The clocks cost ~1 us a call, a fraction of a percent of an env step. Use it to see
which part a speed-up can reach before building one; ``interleaved.py`` gives the ratios.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).parent))

import throughput  # found through the path above: benchmarks/ is not a package

# (label, object of the model to wrap, its method)
PARTS: tuple[tuple[str, Callable[[Any], Any], str], ...] = (
    ("acting (`actor_output`)", lambda model: model.policy, "actor_output"),
    ("env step (vector env)", lambda model: model.env, "step"),
    ("training cycle (`train`)", lambda model: model, "train"),
    ("storing the transition (`add`)", lambda model: model.replay_buffer, "add"),
)


def _clocked(totals: dict[str, float], calls: dict[str, int], label: str,
             method: Callable[..., Any]) -> Callable[..., Any]:
    def timed(*args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        try:
            return method(*args, **kwargs)
        finally:
            totals[label] += time.perf_counter() - start
            calls[label] += 1
    return timed


def measure(profile: str, method: str, learner: str, steps: int) -> list[str]:
    """The Markdown rows of one method's env step, part by part."""
    overrides = {} if learner == "default" else {"learner": learner}
    model, config, callback = throughput.build_dmfbench(profile, method, overrides)
    throughput.warm_up(model, config, callback)
    cycle = config.episodes_per_cycle * 50
    steps = max(cycle, steps // cycle * cycle)
    totals: dict[str, float] = defaultdict(float)
    calls: dict[str, int] = defaultdict(int)
    for label, owner, name in PARTS:
        target = owner(model)
        setattr(target, name, _clocked(totals, calls, label, getattr(target, name)))
    start = time.perf_counter()
    model.learn(steps, callback=callback, reset_num_timesteps=False)
    elapsed = time.perf_counter() - start
    ms = 1e3 / steps
    rows = [f"**{method}**, {throughput.learner_of(model)} learner: {steps / elapsed:.1f} env "
            f"steps/s, {elapsed * ms:.2f} ms an env step", "",
            "| part | ms an env step | share | calls |", "|---|---|---|---|"]
    for label, _, _ in PARTS:
        rows.append(f"| {label} | {totals[label] * ms:.3f} | {totals[label] / elapsed:.0%} | "
                    f"{calls[label]} |")
    rest = elapsed - sum(totals.values())
    rows += [f"| the rest (SB3's loop, callbacks, noise) | {rest * ms:.3f} | "
             f"{rest / elapsed:.0%} | |", ""]
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", default="quick", choices=["smoke", "quick", "paper"])
    parser.add_argument("--methods", default="ddpg-her", metavar="LIST",
                        help=f"from {', '.join(throughput.METHODS)}")
    parser.add_argument("--learner", default="default", choices=throughput.LEARNERS)
    parser.add_argument("--steps", type=int, default=2000, help="timed env steps a method")
    parser.add_argument("--append", type=Path, default=None, help="Markdown file to append to")
    args = parser.parse_args(argv)
    methods = throughput.parse_methods(args.methods, parser)
    if args.steps < 1:
        parser.error(f"--steps {args.steps}: at least 1")
    core = throughput.pin_to_one_core()
    where = f"pinned to core {core}" if core is not None else "not pinned (no affinity here)"
    lines = [f"### Where an env step goes, {args.profile} profile, "
             f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC", "",
             f"One process {where}, 1 torch thread, {args.steps} timed env steps a method "
             f"after its warm-up. {throughput.versions_text(throughput.versions())}", ""]
    for method in methods:
        lines += measure(args.profile, method, args.learner, args.steps)
    throughput.emit(lines, args.append)
    return 0


if __name__ == "__main__":
    sys.exit(main())
