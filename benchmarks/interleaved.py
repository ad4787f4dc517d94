"""Throughput ratios that a drifting machine cannot blur: every path in one process on one core,
taking turns a training cycle at a time.

    python benchmarks/interleaved.py --profile quick --rounds 40
    ../sbxvenv/bin/python benchmarks/interleaved.py --rounds 40 --sbx   # SBX beside them

``throughput.py`` times each path alone in its own process, one after another; on a virtual
machine whose speed moves by a third from one minute to the next, two paths timed a minute
apart can differ by more than the paths do. Here the paths (plain SB3's DDPG + HER, SBX's when
``--sbx`` and this interpreter has ``sbx-rl``, and dmfbench's methods with their default and
eager learners) are built and warmed up in one process pinned to one core, then train in turns:
each round gives every path ``--cycles`` training cycles (2 episodes of env steps and their 40
updates at ``quick``), in a rotating order, so each path meets the machine's slow and fast
seconds alike. A path's env steps/s is its steps over its seconds across the rounds; its ratio
to plain SB3 is that of the two sums, with the spread of the per-round ratios beside it.

What it cannot give: peak memory per path (they share a process; ``throughput.py`` has it),
and a path's speed in a cache left warm by its own previous cycle (each turn begins after
another path's), which costs every path alike.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).parent))

import throughput  # found through the path above: benchmarks/ is not a package

PLAIN = "plain SB3 DDPG+HER"


def build_paths(profile: str, methods: list[str], sbx: bool,
                learners: Sequence[str] = ("default", "eager"),
                overrides: dict[str, str] | None = None) -> dict[str, tuple[Any, Any, Any]]:
    """Every path's (model, config, callback), warmed up, in the table's order: plain SB3, SBX
    when asked, then each method with each of ``learners`` (``default`` is what
    ``learner=auto`` picks), every dmfbench path with ``overrides`` (``--set``)."""
    overrides = overrides or {}
    paths = {PLAIN: throughput.build_plain_sb3(profile)}
    if sbx:
        paths["SBX DDPG+HER"] = throughput.build_sbx(profile)
    for method, learner in throughput.method_learners(methods, list(learners)):
        if learner == "default":
            model, config, callback = throughput.build_dmfbench(profile, method, overrides)
            name = f"dmfbench {method} ({throughput.learner_of(model)})"
            paths[name] = (model, config, callback)
        else:
            paths[f"dmfbench {method}, learner={learner}"] = throughput.build_dmfbench(
                profile, method, {**overrides, "learner": learner})
    for model, config, callback in paths.values():
        throughput.warm_up(model, config, callback)
    return paths


def _finish(model: Any) -> None:
    """Wait for work a path dispatched asynchronously (JAX) before its turn's clock stops."""
    policy = getattr(model, "policy", None)
    state = getattr(policy, "actor_state", None)
    if state is not None:
        import jax

        jax.block_until_ready(state.params)


def interleave(paths: dict[str, tuple[Any, Any, Any]], rounds: int, cycles: int
               ) -> dict[str, list[tuple[int, float]]]:
    """Each round, each path trains ``cycles`` cycles, the order rotating by one a round:
    (env steps, seconds) per path per round."""
    names = list(paths)
    turns: dict[str, list[tuple[int, float]]] = {name: [] for name in names}
    for k in range(rounds):
        for name in names[k % len(names):] + names[:k % len(names)]:
            model, config, callback = paths[name]
            steps = cycles * config.episodes_per_cycle * 50
            start = time.perf_counter()
            model.learn(steps, callback=callback, reset_num_timesteps=False)
            _finish(model)
            turns[name].append((steps, time.perf_counter() - start))
    return turns


def table(turns: dict[str, list[tuple[int, float]]]) -> list[str]:
    """The Markdown rows: env steps/s over all rounds, the ratio to plain SB3 of the sums, and
    the per-round ratios' quartiles."""
    def rate(name: str) -> float:
        return sum(s for s, _ in turns[name]) / sum(t for _, t in turns[name])

    lines = ["| path | env steps/s | vs plain SB3 | per-round ratio: quartiles (min-max) |",
             "|---|---|---|---|"]
    for name in turns:
        per_round = sorted((s / t) / (ps / pt) for (s, t), (ps, pt)
                           in zip(turns[name], turns[PLAIN], strict=True))
        q1, q2, q3 = statistics.quantiles(per_round, n=4) if len(per_round) > 1 else [
            per_round[0]] * 3
        spread = "–" if name == PLAIN else (f"{q1:.2f} / {q2:.2f} / {q3:.2f} "
                                            f"({per_round[0]:.2f}-{per_round[-1]:.2f})")
        lines.append(f"| {name} | {rate(name):.0f} | {rate(name) / rate(PLAIN):.2f}x | "
                     f"{spread} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", default="quick", choices=["smoke", "quick", "paper"])
    parser.add_argument("--methods", default="ddpg-her", metavar="LIST",
                        help="dmfbench methods, each with its default and its eager learner "
                             f"(from {', '.join(throughput.METHODS)}; default ddpg-her)")
    parser.add_argument("--rounds", type=int, default=40, help="turns of every path")
    parser.add_argument("--cycles", type=int, default=1, help="training cycles a turn")
    parser.add_argument("--learners", default="default,eager", metavar="LIST",
                        help="each method's learners (from " + ", ".join(throughput.LEARNERS) +
                             "; default: default,eager; default is what learner=auto picks)")
    parser.add_argument("--sbx", action="store_true",
                        help="SBX's DDPG + HER too (this interpreter needs sbx-rl)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a config field for every dmfbench path, e.g. --set acting=numpy")
    parser.add_argument("--append", type=Path, default=None, help="Markdown file to append to")
    args = parser.parse_args(argv)
    overrides = throughput.parse_set(args.set, parser)
    methods = throughput.parse_methods(args.methods, parser)
    learners = throughput.parse_learners(args.learners, parser)
    if args.rounds < 2 or args.cycles < 1:
        parser.error(f"--rounds {args.rounds} --cycles {args.cycles}: need at least 2 rounds "
                     "of at least 1 cycle")
    if args.sbx:
        import importlib.util

        if importlib.util.find_spec("sbx") is None:
            parser.error(f"--sbx: {sys.executable} has no sbx-rl; run this script with an "
                         "interpreter that has it (docs/PERFORMANCE.md: its venv)")
    core = throughput.pin_to_one_core()
    started = time.perf_counter()
    turns = interleave(build_paths(args.profile, methods, args.sbx, learners, overrides),
                       args.rounds, args.cycles)
    info = throughput.versions()
    where = f"pinned to core {core}" if core is not None else "not pinned (no affinity here)"
    lines = [f"### {args.profile} profile, interleaved, "
             f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC", "",
             f"One process {where}, 1 torch thread; {args.rounds} rounds, each path "
             f"{args.cycles} training cycle(s) a turn in rotating order, after its warm-up "
             f"({time.perf_counter() - started:.0f} s in all)"
             f"{'; every dmfbench path with ' + ' '.join(args.set) if args.set else ''}. "
             f"{throughput.versions_text(info)}", "", *table(turns)]
    throughput.emit(lines, args.append)
    return 0


if __name__ == "__main__":
    sys.exit(main())
