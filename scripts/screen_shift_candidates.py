"""Screen shift-target candidates: the zero-shot success of the primitives a results folder's
runs use (one per seed), on candidate variants from a ``--variants`` file, before registering
any of them (docs/USAGE.md, "Shift targets").

    python scripts/screen_shift_candidates.py candidates.toml -r results/quick -o screen.csv

Each candidate is evaluated as ``dmfbench primitives zero-shot`` evaluates a target (the
deterministic policy, ``-n`` episodes on the runs' evaluation seeds), primitive by primitive in
``--order`` and seed by seed, and dropped as soon as one primitive's success exceeds ``--drop``
(the kind-(b) bound, every primitive at most 0.3; p2 first, the likeliest to exceed it). A row
per evaluation goes to the CSV as it is measured, with the code version and CPU, so that an
interrupted screen keeps what it measured.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

from dmfbench.envs import load_variants_file
from dmfbench.experiments.evaluate import evaluate_run
from dmfbench.experiments.provenance import code_version, cpu_label, host_cpu
from dmfbench.experiments.transfer import read_used
from dmfbench.rl.training import EVAL_SEED_BASE

FIELDS = ("env", "primitive", "seed", "key", "episodes", "success_rate", "code_version", "cpu")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("variants", type=Path, help="TOML/YAML file of candidate variants")
    parser.add_argument("-r", "--results", type=Path, default=Path("results/quick"),
                        help="the results folder whose runs' primitives to use")
    parser.add_argument("-o", "--out", type=Path, required=True, help="CSV to append rows to")
    parser.add_argument("-t", "--task", default="push")
    parser.add_argument("-n", "--episodes", type=int, default=100)
    parser.add_argument("--order", default="p2,p1,p3", help="primitives, in the order to try")
    parser.add_argument("--drop", type=float, default=0.3,
                        help="drop a candidate once a primitive's success exceeds this")
    args = parser.parse_args(argv)

    used = read_used(args.results)
    if used is None:
        parser.error(f"{args.results} records no transfer matrix to take the used primitives from")
    table = used.table[used.table.task == args.task]
    library = args.results / "primitives" / args.task
    candidates = [v.name for v in load_variants_file(args.variants) if v.task == args.task]
    if not candidates:
        parser.error(f"{args.variants} defines no {args.task} variant")
    version, cpu = code_version(), cpu_label(host_cpu())
    new = not args.out.exists()
    with args.out.open("a", newline="") as handle:
        writer = csv.writer(handle)
        if new:
            writer.writerow(FIELDS)
        for env in candidates:
            verdict = "kept"
            for primitive in args.order.split(","):
                rows = table[table.primitive == primitive][["seed", "key"]].drop_duplicates()
                for seed, key in sorted(rows.itertuples(index=False, name=None)):
                    result = evaluate_run(library / primitive / key, env, args.episodes, True,
                                          EVAL_SEED_BASE)
                    writer.writerow([env, primitive, seed, key, args.episodes,
                                     round(result.success_rate, 6), version, cpu])
                    handle.flush()
                    print(f"{env} {primitive} s{seed}: {result.success_rate:.2f}", flush=True)
                    if result.success_rate > args.drop:
                        verdict = f"dropped ({primitive} s{seed} {result.success_rate:.2f})"
                        break
                if verdict != "kept":
                    break
            print(f"{env}: {verdict}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
