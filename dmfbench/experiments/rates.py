"""What the runs of a results folder trained at: env steps per second a core, per kind of run
(scratch, tl, dmf) and learner, from their ``timing.csv``. A grid's plan costs its jobs with
them, and ``dmfbench status`` the jobs left; neither loads torch to read them."""

from __future__ import annotations

import itertools
import math
import statistics
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

from dmfbench.experiments.provenance import cpu_label, host_cpu
from dmfbench.experiments.rundir import CONFIG, TIMING
from dmfbench.rl.methods import find_method
from dmfbench.safe_io import load_json_object, read_text

# Env steps per second of one run on one core (torch at 1 thread), measured on the reference
# machine with `benchmarks/throughput.py` at `quick` settings: scratch and TL runs ~120, DMF (3
# branches in the actor) ~85. Used when the results folder holds no timing of its own.
DEFAULT_STEPS_PER_S = {"scratch": 120.0, "tl": 120.0, "dmf": 85.0}


def measured_rates(results: Path, profile: str) -> tuple[dict[str, float], bool]:
    """Median env steps/s per kind of run (scratch, tl, dmf) over the folder's runs of
    ``profile`` (another profile's networks and batches run at another speed), each run at
    its ``run_rate`` and weighted by the env steps it has trained, and per kind and learner
    where records name theirs (``dmf/jax``: the JAX learner is ~1.2x the compiled one), and
    whether they come from this machine's CPU (its model name and core,
    ``provenance.cpu_label``): when some runs name it, only theirs count, because a results
    folder carried between machines holds rates several times apart. The weight is why a
    running run's first few checkpoints, a rate of one or two stretches, move a kind's rate
    as little as their share of the training behind it; runs of one budget weigh alike."""
    here = cpu_label(host_cpu())  # the core's numbers too: one model name may be two cores
    samples: dict[str, list[tuple[float, int]]] = {}  # kind -> (rate, env steps trained)
    same_cpu: dict[str, list[tuple[float, int]]] = {}
    for timing in results.glob(f"*/{TIMING}"):
        try:
            record = load_json_object(timing.parent / CONFIG)
            if record.get("profile") != profile:
                continue
            method = find_method(record.get("method"))
            if method is None:
                continue
            init = method.init
            rate, trained = run_rate(read_text(timing))
        except (OSError, ValueError, KeyError, IndexError):
            continue
        if rate > 0:
            sample = (rate, trained)
            kinds = [init, *([f"{init}/{record['learner']}"]
                             if isinstance(record.get("learner"), str) else [])]
            cpu = cpu_label(record.get("host"))  # a record is data: `"host": "x"` names none
            for kind in kinds:
                samples.setdefault(kind, []).append(sample)
                if here and cpu == here:
                    same_cpu.setdefault(kind, []).append(sample)
    chosen = same_cpu or samples
    return {k: weighted_median(v) for k, v in chosen.items()}, bool(same_cpu)


def weighted_median(samples: Sequence[tuple[float, int]]) -> float:
    """The median of ``(value, weight)`` samples, weights positive integers: the value at which
    the sorted samples' weight reaches half the total, and the mean of the two values beside
    that point where it falls between them, so that equal weights give ``statistics.median``."""
    ordered = sorted(samples)
    total = sum(weight for _, weight in ordered)
    behind = 0
    for i, (value, weight) in enumerate(ordered):
        behind += weight
        if 2 * behind > total:
            return value
        if 2 * behind == total:
            return (value + ordered[i + 1][0]) / 2
    raise ValueError("weighted_median of no samples")


class RunRate(NamedTuple):
    steps_per_s: float  # 0.0 when no checkpoint was trained
    env_steps: int  # trained by its last checkpoint


def run_rate(timing: str) -> RunRate:
    """A run's env steps/s on its core, read so that a while of sharing it does not count: the
    median of its stretches between trained checkpoints (a ``timing.csv`` row's rate is over
    all its training so far, so a stretch's is the difference of two rows). A run that shares
    its core for a while (tests, a CI run beside a grid) trains slower meanwhile; its rate over
    the whole run would charge that to the job, and its fastest stretch may be one where it had
    the machine to itself. The median is what it held for at least half its training. One
    trained checkpoint: its rate. With it, the env steps it has trained, its weight among the
    folder's runs."""
    points = []  # (env steps, training seconds so far) at each trained checkpoint
    for line in timing.splitlines()[1:]:
        steps, rate = int(line.split(",")[1]), float(line.split(",")[3])
        if steps > 0 and rate > 0 and math.isfinite(rate):
            points.append((steps, steps / rate))
    if not points:
        return RunRate(0.0, 0)
    stretches = [(b_steps - a_steps) / (b_s - a_s)
                 for (a_steps, a_s), (b_steps, b_s) in itertools.pairwise(points)
                 if b_steps > a_steps and b_s > a_s]
    last_steps, last_s = points[-1]
    return RunRate(statistics.median(stretches) if stretches else last_steps / last_s, last_steps)


def costed_rate(rates: dict[str, float], init: str, learner: str | None) -> tuple[float, str]:
    """The env steps/s a run of kind ``init`` on ``learner`` is costed at, and how, where it is
    not measured: its learner's rate where ``rates`` has one (``dmf/jax``); else its kind's on
    another learner times the two learners' ratio on the kinds that ran on both (a grid that
    moves to a faster learner has run its quick kinds on it long before its first DMF run
    ends); else its kind's over all learners; else the default."""
    own = rates.get(f"{init}/{learner}")
    if own is not None:
        return own, ""
    ratios: dict[str, list[float]] = {}  # another learner -> this one's speed over it, by kind
    for key, rate in rates.items():
        kind, _, other = key.partition("/")
        if other and other != learner and f"{init}/{other}" in rates \
                and f"{kind}/{learner}" in rates:
            ratios.setdefault(other, []).append(rates[f"{kind}/{learner}"] / rate)
    if ratios:  # the learner the most kinds ran on both, the first by name among equals
        other = max(sorted(ratios), key=lambda name: len(ratios[name]))
        ratio = statistics.median(ratios[other])
        return rates[f"{init}/{other}"] * ratio, f"{init} on {learner} as on {other} x{ratio:.2f}"
    return rates.get(init, DEFAULT_STEPS_PER_S[init]), ""


def rates_text(rates: dict[str, float], scaled: Sequence[str] = ()) -> str:
    """The rates a cost was reckoned at, as the grid's plan and ``status`` print them: each
    kind's over all learners, with each learner's where the records name them (``dmf 82
    (compiled 67, jax 82)``), then how the jobs on a learner their kind has not run on were
    costed (``costed_rate``)."""
    parts = []
    for kind in sorted({key.partition("/")[0] for key in rates}):
        learners = sorted(key.partition("/")[2] for key in rates
                          if key.startswith(f"{kind}/"))
        plain = rates.get(kind)
        if len(learners) == 1:
            only = f"{kind}/{learners[0]}"
            parts.append(f"{kind} {rates.get(kind, rates[only]):.0f} ({learners[0]})")
        elif learners:
            each = ", ".join(f"{name} {rates[f'{kind}/{name}']:.0f}" for name in learners)
            parts.append(f"{kind} {plain:.0f} ({each})" if plain is not None else
                         f"{kind}: {each}")
        elif plain is not None:
            parts.append(f"{kind} {plain:.0f}")
    return ", ".join([*parts, *scaled])
