"""Training throughput: env steps per second of dmfbench against plain stable-baselines3 and
against the physics limit, with the same learning settings.

    python benchmarks/throughput.py --profile quick --steps 3000
    python benchmarks/throughput.py --profile paper --steps 2000 --append docs/PERFORMANCE.md
    python benchmarks/throughput.py --methods dmf3-mgr --repeat 3   # one method's two learners

Measured, each in its own process (so peak RSS is per run), on the same variant (push p1, which
is stock FetchPush-v4) for the same number of env steps after the same warm-up:

1. the limit: random-action env steps (t_env) and the pure cost of one learner update with the
   same networks and batch on a fixed batch (t_update): 1 / (t_env + updates_per_step * t_update);
2. plain SB3: ``DDPG("MultiInputPolicy")`` + ``HerReplayBuffer`` on gymnasium-robotics'
   FetchPush-v4 with the profile's updates per env step, batch, networks, buffer, HER settings and
   Gaussian noise;
3. dmfbench's own training path for ``ddpg-her``, ``ddpg-her-mgr`` and ``dmf3-mgr``, with the
   learner a run gets by default (``learner=auto``: compiled at these budgets) and with the eager
   reference (``learner=eager``);
4. the roofline (``roofline.py``): the update's GEMMs and FLOPs, the single-thread GEMM speed at
   their shapes, and the share of it the eager and the compiled update reach.
5. SBX (``sbx-rl``, SB3's API on JAX), the peer a user would pick for speed: its DDPG with SB3's
   ``HerReplayBuffer`` at plain SB3's settings, when this interpreter has ``sbx`` or
   ``--sbx-python`` names one that has (install CPU torch in that venv before ``sbx-rl``).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import platform
import resource
import sys
import time
from collections.abc import Callable
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

# The dmfbench paths, and those whose update the roofline rows measure (DDPG's and DMF-3's).
METHODS = ("ddpg-her", "ddpg-her-mgr", "dmf3-mgr")
_ROOFLINE_METHODS = ("ddpg-her", "dmf3-mgr")


def _ratio(value: float, base: float) -> str:
    """``value / base`` as a table cell, "–" when the base was not measured."""
    return f"{value / base:.2f}" if base == base else "–"  # base != base: NaN


def _settings(profile: str) -> Any:
    from dmfbench.rl.config import get_profile

    return get_profile(profile)


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def measure_limit(profile: str, steps: int) -> dict[str, float]:
    """t_env and t_update, and the limit they imply."""
    import gymnasium as gym
    import torch

    import dmfbench  # noqa: F401
    from dmfbench.rl.buffers import HerBuffer
    from dmfbench.rl.ddpg import HerDDPG
    from dmfbench.rl.methods import parse_method
    from dmfbench.rl.normalize import NormalizerCallback
    from dmfbench.rl.training import build_model, make_env

    torch.set_num_threads(1)
    config = _settings(profile)
    env = gym.make("dmfbench/Push-p1-v0")
    env.reset(seed=0)
    env.action_space.seed(0)
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    t_env = (time.perf_counter() - start) / steps
    model = build_model(parse_method("ddpg-her"), config,
                        make_env("push", "p1", config, mgr=False, noise_std=0.0), 0)
    assert isinstance(model, HerDDPG)  # every method timed here is DDPG's
    model.learn(max(config.learning_starts, 500), callback=NormalizerCallback())
    buffer = model.replay_buffer
    assert isinstance(buffer, HerBuffer)
    batch = buffer.sample(config.batch_size)
    n = 100
    model.gradient_step(batch)  # warm-up (allocations, optimiser state)
    start = time.perf_counter()
    for _ in range(n):
        model.gradient_step(batch)
    t_update = (time.perf_counter() - start) / n
    ratio = config.updates_per_cycle / (config.episodes_per_cycle * 50)
    return {"t_env_ms": t_env * 1e3, "t_update_ms": t_update * 1e3, "updates_per_step": ratio,
            "steps_per_s": 1.0 / (t_env + ratio * t_update), "peak_rss_mb": _peak_rss_mb()}


def _peer_settings(c: Any) -> dict[str, Any]:
    """The profile's learning settings as SB3's (and SBX's) DDPG constructor takes them: one
    place, so plain SB3 and SBX are measured on the same settings."""
    import numpy as np
    from stable_baselines3 import HerReplayBuffer
    from stable_baselines3.common.noise import NormalActionNoise

    return {"learning_rate": c.learning_rate, "buffer_size": c.buffer_size,
            "learning_starts": c.learning_starts, "batch_size": c.batch_size, "tau": c.tau,
            "gamma": c.gamma, "train_freq": (c.episodes_per_cycle, "episode"),
            "gradient_steps": c.updates_per_cycle,
            "action_noise": NormalActionNoise(np.zeros(4), c.noise_std * np.ones(4)),
            "replay_buffer_class": HerReplayBuffer,
            "replay_buffer_kwargs": {"n_sampled_goal": c.n_sampled_goal,
                                     "goal_selection_strategy": c.goal_selection_strategy},
            "policy_kwargs": {"net_arch": list(c.net_arch)}, "seed": 0, "verbose": 0}


def _quiet(model: Any) -> Any:
    """The model with a logger that writes nowhere: SB3's default makes an empty SB3-<date>
    folder in the system's temp dir at every ``learn()`` (a benchmark run left hundreds)."""
    from stable_baselines3.common.logger import Logger

    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


def build_plain_sb3(profile: str) -> tuple[Any, Any, Any]:
    """Plain SB3 DDPG + HerReplayBuffer on stock FetchPush-v4 with the profile's settings:
    (model, config, callback)."""
    import gymnasium as gym
    import gymnasium_robotics
    import torch
    from stable_baselines3 import DDPG

    torch.set_num_threads(1)
    gym.register_envs(gymnasium_robotics)
    c = _settings(profile)
    return _quiet(DDPG("MultiInputPolicy", gym.make("FetchPush-v4"), **_peer_settings(c))), c, None


def measure_plain_sb3(profile: str, steps: int) -> dict[str, float]:
    """Plain SB3's env steps per second (``build_plain_sb3``)."""
    return _timed_learn(*build_plain_sb3(profile), steps=steps)


def build_sbx(profile: str) -> tuple[Any, Any, Any]:
    """SBX's DDPG (``sbx-rl``: SB3's API on JAX) + SB3's ``HerReplayBuffer`` on stock
    FetchPush-v4 with the plain-SB3 path's settings, the peer a user would pick for speed:
    (model, config, callback). Pin its process to one core (``pin_to_one_core``): XLA's flags
    alone do not keep it on one."""
    os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false")
    import gymnasium as gym
    import gymnasium_robotics
    import sbx
    from sbx.td3.policies import TD3Policy

    gym.register_envs(gymnasium_robotics)
    c = _settings(profile)
    # SBX's DDPG names only "MlpPolicy"; its TD3Policy (the same class, as SBX's TD3 names it
    # "MultiInputPolicy") flattens dict observations.
    return _quiet(sbx.DDPG(TD3Policy, gym.make("FetchPush-v4"), **_peer_settings(c))), c, None


def measure_sbx(profile: str, steps: int) -> dict[str, float]:
    """SBX's env steps per second (``build_sbx``)."""
    import sbx

    return {**_timed_learn(*build_sbx(profile), steps=steps), "sbx": sbx.__version__}


def _sbx_elsewhere(python: str, profile: str, steps: int) -> dict[str, Any]:
    """The SBX path in another interpreter (a venv with ``sbx-rl``), its result as JSON."""
    import json
    import subprocess

    done = subprocess.run([python, __file__, "--sbx-only", "--profile", profile,
                           "--steps", str(steps)], capture_output=True, text=True)
    lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
    if done.returncode != 0 or not lines:
        tail = (done.stderr.strip().splitlines() or ["no output"])[-1]
        return {"error": f"{python}: {tail}"}
    return json.loads(lines[-1])


def warm_up(model: Any, config: Any, callback: Any) -> float:
    """Train past ``learning_starts`` and one cycle of updates (a compiled learner compiles
    here); the seconds it took."""
    cycle = config.episodes_per_cycle * 50
    warmup = ((config.learning_starts + cycle) // cycle + 1) * cycle
    start = time.perf_counter()
    model.learn(warmup, callback=callback)
    return time.perf_counter() - start


def _timed_learn(model: Any, config: Any, callback: Any, steps: int) -> dict[str, float]:
    cycle = config.episodes_per_cycle * 50
    warmup_s = warm_up(model, config, callback)
    steps = max(cycle, steps // cycle * cycle)
    start = time.perf_counter()
    model.learn(steps, callback=callback, reset_num_timesteps=False)
    elapsed = time.perf_counter() - start
    return {"steps_per_s": steps / elapsed, "seconds": elapsed, "warmup_s": warmup_s,
            "peak_rss_mb": _peak_rss_mb()}


def build_dmfbench(profile: str, method: str, overrides: dict[str, Any] | None = None
                   ) -> tuple[Any, Any, Any]:
    """dmfbench's training path (build_model + its callbacks) for ``method`` on push p1, with
    the learner a run of it gets: (model, config, callback)."""
    import torch

    import dmfbench  # noqa: F401
    from dmfbench.rl.config import apply_overrides
    from dmfbench.rl.ddpg import HerDDPG
    from dmfbench.rl.learners import use_learner
    from dmfbench.rl.methods import parse_method
    from dmfbench.rl.normalize import NormalizerCallback
    from dmfbench.rl.training import build_model, make_env, untrained_primitives

    torch.set_num_threads(1)
    config = apply_overrides(_settings(profile), overrides or {})
    parsed = parse_method(method)
    env = make_env("push", "p1", config, mgr=parsed.uses_mgr, noise_std=config.mgr_noise_std,
                   seed=0)
    # Throughput does not depend on what primitives learned: untrained ones will do.
    folders = untrained_primitives(config, None, parsed.n_primitives)
    model = build_model(parsed, config, env, 0, folders)
    assert isinstance(model, HerDDPG)  # every method timed here is DDPG's
    use_learner(model, config, "cpu")  # as trainer.train_run does
    return model, config, NormalizerCallback()


def measure_dmfbench(profile: str, steps: int, method: str,
                     overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """dmfbench's env steps per second (``build_dmfbench``)."""
    model, config, callback = build_dmfbench(profile, method, overrides)
    return {**_timed_learn(model, config, callback, steps=steps),
            "learner": learner_of(model)}


LEARNERS = ("default", "eager", "compiled", "jax")


def parse_methods(text: str, parser: argparse.ArgumentParser) -> list[str]:
    """``--methods``: names from :data:`METHODS` (a one-line error naming them otherwise)."""
    methods = [name.strip() for name in text.split(",") if name.strip()]
    if not methods or any(name not in METHODS for name in methods):
        parser.error(f"--methods {text!r}: valid methods are {', '.join(METHODS)}")
    return methods


def parse_learners(text: str, parser: argparse.ArgumentParser) -> list[str]:
    """``--learners``: names from :data:`LEARNERS` (``default``: what ``learner=auto`` picks)."""
    learners = [name.strip() for name in text.split(",") if name.strip()]
    if not learners or any(name not in LEARNERS for name in learners):
        parser.error(f"--learners {text!r}: valid learners are {', '.join(LEARNERS)}")
    return learners


def parse_set(pairs: list[str], parser: argparse.ArgumentParser) -> dict[str, str]:
    """``--set KEY=VALUE`` options (a one-line error for one without ``=``)."""
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            parser.error(f"--set {pair!r}: expected KEY=VALUE, e.g. --set learner=jax")
        out[key] = value
    return out


def method_learners(methods: list[str], learners: list[str]) -> list[tuple[str, str]]:
    """Every (method, learner) to time, method by method."""
    return [(method, learner) for method in methods for learner in learners]


def learner_of(model: Any) -> str:
    """Which learner a dmfbench model updates with (``use_compiled_update`` sets it)."""
    if getattr(model, "jax_update", None) is not None:
        return "jax"
    return "compiled" if getattr(model, "compiled_update", None) is not None else "eager"


def measure_roofline(profile: str, method: str, learner: str) -> dict[str, Any]:
    """``roofline.measure`` for one method and learner (in its own process, one thread)."""
    sys.path.insert(0, str(Path(__file__).parent))
    import roofline

    return roofline.measure(profile, method, overrides={"learner": learner})


def pin_to_one_core() -> int | None:
    """Bind this process, every thread it has or starts, to one core (the last it may use).

    "1 torch thread" does not make a path single-core: XLA's CPU client runs its own thread
    pool whatever ``XLA_FLAGS`` say (measured: SBX's JAX took ~1.7 cores of an idle pair), so
    a wall-clock comparison of SBX with one-thread torch paths would favour SBX. Pinned, every
    path gets the same one core. Returns the core, or None where affinity cannot be set."""
    if not hasattr(os, "sched_setaffinity"):
        return None
    core = max(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {core})
    return core


def _child(queue: Any, name: str, args: tuple[Any, ...]) -> None:
    pin_to_one_core()
    functions: dict[str, Callable[..., dict[str, Any]]] = {
        "limit": measure_limit, "plain-sb3": measure_plain_sb3, "sbx": measure_sbx,
        "dmfbench": measure_dmfbench, "roofline": measure_roofline}
    try:
        queue.put((name, functions[args[0]](*args[1:])))
    except Exception as exc:  # report, do not hang the parent
        queue.put((name, {"error": f"{type(exc).__name__}: {exc}"}))


def _median_round(results: list[dict[str, Any]]) -> dict[str, Any]:
    """The round whose env steps/s is the median (an error if every round failed)."""
    ok = sorted((r for r in results if "error" not in r), key=lambda r: r["steps_per_s"])
    return ok[(len(ok) - 1) // 2] if ok else results[0]


def run_isolated(name: str, *args: Any) -> dict[str, Any]:
    """Run one measurement in a fresh process (spawned: clean memory, one thread)."""
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=_child, args=(queue, name, args))
    proc.start()
    import queue as queues

    while True:  # a child that dies without reporting (a crash, an import error) is an error row
        try:
            _, result = queue.get(timeout=5.0)
            break
        except queues.Empty:
            if not proc.is_alive():
                result = {"error": f"its process exited with code {proc.exitcode} "
                                   "before reporting"}
                break
    proc.join()
    return result


def emit(lines: list[str], append: Path | None) -> None:
    """Print a measurement's Markdown and, given a file, append it there."""
    text = "\n".join(lines) + "\n"
    print(text)
    if append:
        with append.open("a") as handle:
            handle.write("\n" + text)


def versions_text(info: dict[str, str]) -> str:
    """The libraries and the CPU, as every measurement's header states them."""
    return (f"torch {info['torch']}, SB3 {info['stable_baselines3']}, MuJoCo {info['mujoco']}, "
            f"Python {info['python']}, CPU: {info['cpu']} ({info['isa']}), BLAS: {info['blas']}.")


def versions() -> dict[str, str]:
    """Library versions and the CPU."""
    import mujoco
    import stable_baselines3
    import torch

    from dmfbench.experiments.provenance import blas_version, cpu_label, host_cpu, isa_flags

    # The model name and the core (a VM's "AMD EPYC" may be a Zen 2 or a Zen 3).
    cpu = cpu_label(host_cpu()) or platform.processor() or platform.machine()
    return {"torch": torch.__version__, "stable_baselines3": stable_baselines3.__version__,
            "mujoco": mujoco.__version__, "python": platform.python_version(), "cpu": cpu,
            "isa": ", ".join(isa_flags()) or "not reported",
            "blas": blas_version()}  # says where the oneMKL shim was loaded: other kernels


def main(argv: list[str] | None = None) -> int:
    """Run every measurement, print the table, optionally append it to a Markdown file."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", default="quick", choices=["smoke", "quick", "paper"])
    parser.add_argument("--steps", type=int, default=3000, help="timed env steps per path")
    parser.add_argument("--append", type=Path, default=None, help="Markdown file to append to")
    parser.add_argument("--repeat", type=int, default=1,
                        help="rounds over every path, in turn; each row is the median round (a "
                             "shared or virtual machine's speed drifts: rounds interleave it)")
    parser.add_argument("--sbx-python", default=None, metavar="PYTHON",
                        help="an interpreter with sbx-rl installed (a venv with CPU torch "
                             "installed first, else sbx pulls torch's CUDA build), for SBX's "
                             "row when this one lacks it")
    parser.add_argument("--methods", default=",".join(METHODS), metavar="LIST",
                        help="dmfbench methods to time, each with its default and its eager "
                             f"learner (default: {','.join(METHODS)}); the roofline rows follow "
                             f"({', '.join(_ROOFLINE_METHODS)} among them)")
    parser.add_argument("--learners", default="default,eager", metavar="LIST",
                        help="each method's learners (from " + ", ".join(LEARNERS) + "; "
                             "default: default,eager; default is what learner=auto picks)")
    parser.add_argument("--sbx-only", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    methods = parse_methods(args.methods, parser)
    learners = parse_learners(args.learners, parser)
    if args.sbx_only:  # the child of --sbx-python: one JSON line
        import json

        pin_to_one_core()
        print(json.dumps(measure_sbx(args.profile, args.steps)))
        return 0
    config = _settings(args.profile)
    limit = run_isolated("limit", "limit", args.profile, args.steps)
    paths: dict[str, tuple[Any, ...]] = {"plain SB3 DDPG+HER": ("plain-sb3", args.profile,
                                                                args.steps)}
    import importlib.util

    if importlib.util.find_spec("sbx") is not None:
        paths["SBX DDPG+HER"] = ("sbx", args.profile, args.steps)
    elif args.sbx_python:
        paths["SBX DDPG+HER"] = ("sbx-elsewhere", args.sbx_python, args.profile, args.steps)
    for method, learner in method_learners(methods, learners):
        if learner == "default":
            paths[f"dmfbench {method}"] = ("dmfbench", args.profile, args.steps, method)
        else:
            paths[f"dmfbench {method}, learner={learner}"] = (
                "dmfbench", args.profile, args.steps, method, {"learner": learner})

    def measure(name: str, spec: tuple[Any, ...]) -> dict[str, Any]:
        if spec[0] == "sbx-elsewhere":
            return _sbx_elsewhere(*spec[1:])
        return run_isolated(name, *spec)

    rounds = [{name: measure(name, spec) for name, spec in paths.items()}
              for _ in range(max(1, args.repeat))]
    rows = {name: _median_round([r[name] for r in rounds]) for name in paths}
    # On a machine whose speed drifts, a ratio of two paths is steadier within one round (the
    # paths run back to back) than across rounds: each row's ratio to plain SB3 is the median
    # of its per-round ratios, and the rows list every round's.
    plain_name = "plain SB3 DDPG+HER"
    # In round order, so that two rows' k-th entries come from the same round (NaN where either
    # path failed in that round); the median is over the rounds that have one.
    ratios = {name: [r[name]["steps_per_s"] / r[plain_name]["steps_per_s"]
                     if "error" not in r[name] and "error" not in r[plain_name] else float("nan")
                     for r in rounds]
              for name in paths}
    # The roofline rows of the learners timed ("default" is the compiled one at these budgets).
    timed = {method: {"compiled" if name == "default" else name
                      for m, name in method_learners(methods, learners) if m == method}
             for method in _ROOFLINE_METHODS if method in methods}
    roofs = {(method, learner): run_isolated("roofline", "roofline", args.profile, method,
                                             learner)
             for method in timed for learner in ("eager", "compiled", "jax")
             if learner in timed[method]}
    plain = rows["plain SB3 DDPG+HER"].get("steps_per_s", float("nan"))
    # The column "vs eager ddpg-her" needs that path: NaN (printed "–") when it was not timed.
    base = rows.get("dmfbench ddpg-her, learner=eager", {}).get("steps_per_s", float("nan"))
    info = versions()
    pinned = (f"each path pinned to core {max(os.sched_getaffinity(0))}"
              if hasattr(os, "sched_getaffinity") else "paths not pinned (no affinity here)")
    lines = [
        f"### {args.profile} profile, {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC",
        "",
        f"net_arch {list(config.net_arch)}, batch {config.batch_size}, "
        f"{config.updates_per_cycle} updates per {config.episodes_per_cycle} episodes "
        f"({limit['updates_per_step']:.2f} per env step), buffer {config.buffer_size}, "
        f"{args.steps} timed env steps after warm-up, 1 torch thread, {pinned}, median of "
        f"{args.repeat} "
        f"interleaved round(s) (env steps/s: the median round; ratios to plain SB3: the median "
        f"of each round's ratio, every round's listed). {versions_text(info)}",
        "",
        f"Limit: t_env {limit['t_env_ms']:.2f} ms, t_update {limit['t_update_ms']:.2f} ms -> "
        f"{limit['steps_per_s']:.0f} env steps/s.",
        "",
        "| path | env steps/s | vs plain SB3 | vs plain SB3 by round | vs limit | "
        "vs eager ddpg-her | warm-up (s) | peak RSS (MB) |",
        "|---|---|---|---|---|---|---|---|",
        f"| limit (eager update) | {limit['steps_per_s']:.0f} | "
        f"{limit['steps_per_s'] / plain:.2f}x | – | 1.00 | – | – | "
        f"{limit['peak_rss_mb']:.0f} |",
    ]
    for name, row in rows.items():
        if "error" in row:
            lines.append(f"| {name} | error: {row['error']} | | | | | | |")
            continue
        sps = row["steps_per_s"]
        learner = f" ({row['learner']})" if "learner" in row and "learner=" not in name else ""
        paired = ratios[name]
        finite = sorted(x for x in paired if x == x)
        median = finite[(len(finite) - 1) // 2] if finite else float("nan")
        lines.append(f"| {name}{learner} | {sps:.0f} | {median:.2f}x | "
                     f"{' / '.join(f'{x:.2f}' for x in paired)} | "
                     f"{sps / limit['steps_per_s']:.2f} | {_ratio(sps, base)} | "
                     f"{row.get('warmup_s', float('nan')):.1f} | {row['peak_rss_mb']:.0f} |")
    if roofs:
        lines += ["", "The update against the roofline (single-thread GEMM speed at the update's "
                  "own shapes, the best of torch, numpy and XLA where installed for each; fixed "
                  "batch, median of 100):", "",
                  "| method | learner | GEMMs | MFLOP | update (ms) | GFLOP/s | roofline (ms) | "
                  "of roofline |", "|---|---|---|---|---|---|---|---|"]
        for (method, learner), roof in roofs.items():
            if "error" in roof:
                lines.append(f"| {method} | {learner} | error: {roof['error']} | | | | | |")
                continue
            lines.append(f"| {method} | {learner} | {roof['gemms']} | {roof['mflop']:.1f} | "
                         f"{roof['t_update_ms']:.2f} | {roof['achieved_gflops']:.0f} | "
                         f"{roof['roofline_ms']:.2f} | {roof['of_roofline']:.2f} |")
        first = next(iter(roofs.values()))
        if "error" not in first:
            speeds = ", ".join(f"{key[len('gemm256_'):-len('_gflops')]} {value:.0f} GFLOP/s"
                               for key, value in first.items()
                               if key.startswith("gemm256_") and key.endswith("_gflops"))
            lines += ["", f"Single-thread fp32 GEMM 256x256x256: {speeds}."]
    emit(lines, args.append)
    return 0


if __name__ == "__main__":
    sys.exit(main())
