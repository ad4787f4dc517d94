"""Learning curves: success against env steps for a method on a variant over seeds, plotted beside
the plain-SB3 anchor curve (``dmfbench/data/anchor_plain_sb3_fetchpush.csv``).

    python benchmarks/learning.py --method ddpg-her --task push --env p1 --seeds 0 1 2 \\
        --steps 250000 --every 10000 --out docs/learning

Each seed is a normal dmfbench run (profile ``quick`` unless ``--profile``) whose checkpoints are
every ``--every`` env steps; the CSV has one row per seed and checkpoint. Interrupted runs resume
from their last checkpoint; ``--no-train`` plots what the run folders hold so far.
"""

from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor
from importlib import resources
from pathlib import Path

import pandas as pd


def run_seed(args: argparse.Namespace, seed: int) -> pd.DataFrame:
    """Train one seed and return its curve."""
    from dmfbench.experiments.runs import execute
    from dmfbench.experiments.spec import make_spec

    labels = list(range(1, args.steps // args.every + 1))
    overrides = [f"epoch_steps={args.every}", f"checkpoints={','.join(map(str, labels))}",
                 f"eval_episodes={args.eval_episodes}", *args.set]
    spec = make_spec(args.method, args.task, args.env, seed, args.profile, overrides)
    if args.no_train:
        from dmfbench.experiments.rundir import RunFolder

        folder = Path(args.results) / spec.run_id
        rows = RunFolder(folder).rows() if (folder / "checkpoints.csv").exists() else []
        if not rows:  # a curve file rebuilt now would silently lose this seed's earlier rows
            print(f"[seed {seed}] no checkpoints in {folder}; this seed is left out",
                  file=sys.stderr, flush=True)
    else:
        folder, rows = execute(spec, Path(args.results), resume=True,
                               log=lambda line: print(f"[seed {seed}] {line}", flush=True))
    return pd.DataFrame([{"method": args.method, "task": args.task, "env": args.env, "seed": seed,
                          "profile": args.profile, "env_steps": r.env_steps,
                          "success_rate": r.success_rate, "sparse_return": r.sparse_return,
                          "wall_s": r.wall_s, "run": folder.name} for r in rows])


def plot(curves: pd.DataFrame, path: Path, title: str, with_anchor: bool = True) -> Path:
    """Success against env steps per seed, their mean, and (FetchPush only, where it was
    measured) the plain-SB3 anchor."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with resources.files("dmfbench.data").joinpath("anchor_plain_sb3_fetchpush.csv").open() as f:
        anchor = pd.read_csv(f)
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for seed, group in curves.groupby("seed"):
        ax.plot(group.env_steps, group.success_rate, alpha=0.4, label=f"seed {seed}")
    mean = curves.groupby("env_steps").success_rate.mean()
    ax.plot(mean.index, mean.values, color="black", lw=2, label="dmfbench (mean)")
    for (config, group), style in zip(anchor.groupby("config") if with_anchor else [],
                                      ("--", ":", "-.")):
        ax.plot(group.env_steps, group.success_rate, style, color="tab:red",
                label=f"plain SB3 anchor: {config}")
    ax.set_xlabel("env steps")
    ax.set_ylabel("success rate")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def summarise(curves: pd.DataFrame, marks: tuple[int, ...] = (100_000, 250_000),
              threshold: float = 0.5) -> str:
    """Markdown table: per seed, success at each mark (or "-" if not reached yet), the first env
    step with success >= ``threshold``, and the last checkpoint."""
    header = ["seed", *[f"success @ {m // 1000}k" if m % 1000 == 0 else f"success @ {m:,}"
                        for m in marks],
              f"first step with success >= {threshold}", "last checkpoint"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for seed, group in curves.sort_values("env_steps").groupby("seed"):
        at = dict(zip(group.env_steps, group.success_rate))
        reached = group[group.success_rate >= threshold]
        first = f"{int(reached.env_steps.iloc[0]):,}" if len(reached) else "not reached"
        last = group.iloc[-1]
        cells = [str(seed), *[f"{at[m]:.2f}" if m in at else "-" for m in marks], first,
                 f"{last.success_rate:.2f} @ {int(last.env_steps):,}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def output_name(method: str, task: str, env: str, overrides: list[str]) -> str:
    """File stem of a curve: ``<method>_<task>_<env>[_<key>-<value>...]``. Overrides are part of
    the name, so ablations never overwrite the full recipe's curves; no ``=`` or ``,`` in it."""
    return "_".join([method, task, env,
                     *(item.replace("=", "-").replace(",", "-") for item in overrides)])


def main(argv: list[str] | None = None) -> int:
    """Parse arguments, train the seeds (in parallel with ``--workers``), write CSV and plot."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--method", default="ddpg-her")
    parser.add_argument("--task", default="push")
    parser.add_argument("--env", default="p1")
    parser.add_argument("--seeds", nargs="+", default=["3"],
                        help="N (seeds 0..N-1) or a list: 0,2,5 or 0 2 5 (as dmfbench's --seeds)")
    parser.add_argument("--steps", type=int, default=250_000)
    parser.add_argument("--every", type=int, default=10_000)
    parser.add_argument("--eval-episodes", type=int, default=50)
    parser.add_argument("--profile", default="quick")
    parser.add_argument("--set", action="append", default=[], help="config override key=value")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--results", default="results/learning")
    parser.add_argument("--out", default="docs/learning")
    parser.add_argument("--no-train", action="store_true",
                        help="only plot what the run folders hold (partial runs included)")
    args = parser.parse_args(argv)
    from dmfbench.experiments.runs import parse_seeds

    try:
        args.seeds = parse_seeds(",".join(args.seeds) if len(args.seeds) > 1 else args.seeds[0])
    except ValueError as exc:
        parser.error(str(exc))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.workers == 1:  # in this process: tracebacks and Ctrl-C as usual
        curves = pd.concat([run_seed(args, seed) for seed in args.seeds])
    else:
        with ProcessPoolExecutor(args.workers) as pool:
            curves = pd.concat(pool.map(run_seed, [args] * len(args.seeds), args.seeds))
    name = output_name(args.method, args.task, args.env, args.set)
    curves.to_csv(out / f"{name}.csv", index=False)
    path = plot(curves, out / f"{name}.png",
                " ".join([args.method, f"{args.task}/{args.env}", *args.set]),
                with_anchor=args.task == "push")
    summary = summarise(curves, marks=tuple(sorted({100_000, 250_000, args.steps})))
    (out / f"{name}_summary.md").write_text(summary)
    print(curves.pivot_table(index="env_steps", columns="seed", values="success_rate"))
    print(summary)
    print(f"wrote {out / (name + '.csv')}, {out / (name + '_summary.md')} and {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
