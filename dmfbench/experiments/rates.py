"""What the runs of a results folder trained at: env steps per second a core, per kind of run
(scratch, tl, dmf) and learner, from their ``timing.csv``. A grid's plan costs its jobs with
them, and ``dmfbench status`` the jobs left; neither loads torch to read them."""

from __future__ import annotations

import math
import statistics
from pathlib import Path

from dmfbench.experiments.provenance import cpu_model
from dmfbench.experiments.rundir import CONFIG, TIMING
from dmfbench.rl.methods import find_method
from dmfbench.safe_io import load_json_object, read_text

# Env steps per second of one run on one core (torch at 1 thread), measured on the reference
# machine with `benchmarks/throughput.py` at `quick` settings: scratch and TL runs ~120, DMF (3
# branches in the actor) ~85. Used when the results folder holds no timing of its own.
DEFAULT_STEPS_PER_S = {"scratch": 120.0, "tl": 120.0, "dmf": 85.0}


def measured_rates(results: Path, profile: str) -> tuple[dict[str, float], bool]:
    """Median env steps/s per kind of run (scratch, tl, dmf) over the folder's timing.csv files
    of ``profile`` (another profile's networks and batches run at another speed), and per kind
    and learner where records name theirs (``dmf/jax``: the JAX learner is ~1.2x the compiled
    one), and whether they come from this machine's CPU: when some runs name it, only theirs
    count, because a results folder carried between machines holds rates several times apart."""
    here = cpu_model()
    samples: dict[str, list[float]] = {}
    same_cpu: dict[str, list[float]] = {}
    for timing in results.glob(f"*/{TIMING}"):
        try:
            record = load_json_object(timing.parent / CONFIG)
            if record.get("profile") != profile:
                continue
            method = find_method(record.get("method"))
            if method is None:
                continue
            init = method.init
            lines = read_text(timing).splitlines()
            rate = float(lines[-1].split(",")[3])
        except (OSError, ValueError, KeyError, IndexError):
            continue
        if not math.isfinite(rate):
            continue
        if rate > 0:
            kinds = [init, *([f"{init}/{record['learner']}"]
                             if isinstance(record.get("learner"), str) else [])]
            host = record.get("host")  # a record is data: `"host": "x"` names no CPU
            cpu = host.get("cpu") if isinstance(host, dict) else None
            for kind in kinds:
                samples.setdefault(kind, []).append(rate)
                if here and cpu == here:
                    same_cpu.setdefault(kind, []).append(rate)
    chosen = same_cpu or samples
    return {k: statistics.median(v) for k, v in chosen.items()}, bool(same_cpu)


def rate_of(rates: dict[str, float], init: str, learner: str | None) -> float:
    """The env steps/s a run of kind ``init`` on ``learner`` is costed at: its learner's rate
    where ``rates`` has one (``dmf/jax``), else its kind's over all learners, else the default."""
    return rates.get(f"{init}/{learner}", rates.get(init, DEFAULT_STEPS_PER_S[init]))
