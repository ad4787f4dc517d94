"""What one learner update costs against what the core can do: the update's GEMMs (recorded from a
real update, so DMF's fused first layer counts as it runs), their FLOPs, the single-thread GEMM
speed at each of those shapes (torch, numpy and XLA where the jax extra is installed), and the
GFLOP/s the update achieves.

    python benchmarks/roofline.py --profile quick --method ddpg-her
    python benchmarks/roofline.py --profile quick --method dmf3-mgr

``throughput.py`` runs the same measurement in its own process and prints it beside the env
steps per second. The roofline is the time the update's GEMMs would take each at the best speed
measured for its shape (torch, numpy or XLA, one thread): the update cannot run faster than that
without fewer FLOPs; "of roofline" is that time over the update's measured time.
"""

from __future__ import annotations

import os

# One thread for every BLAS, as a run has (torch is set to 1 below): numpy's OpenBLAS would
# otherwise use every core and overstate the roofline. Set before numpy is first imported.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections import Counter  # noqa: E402
from typing import Any  # noqa: E402

# The matrix products torch's CPU kernels run; each recorded as (M, K, N, batch).
_GEMM_OPS = ("mm", "addmm", "bmm", "baddbmm")


def record_gemms(step: Any) -> Counter[tuple[int, int, int, int]]:
    """The GEMM shapes ``step()`` runs, with how often each runs (backward included)."""
    import torch
    from torch.utils._python_dispatch import TorchDispatchMode

    shapes: Counter[tuple[int, int, int, int]] = Counter()

    class Recorder(TorchDispatchMode):
        def __torch_dispatch__(self, func: Any, types: Any, args: Any = (), kwargs: Any = None) -> Any:
            name = func.overloadpacket.__name__
            if name in _GEMM_OPS:
                a, b = (args[1], args[2]) if name in ("addmm", "baddbmm") else (args[0], args[1])
                if a.dim() == 3:
                    shapes[(a.shape[1], a.shape[2], b.shape[2], a.shape[0])] += 1
                else:
                    shapes[(a.shape[0], a.shape[1], b.shape[1], 1)] += 1
            return func(*args, **(kwargs or {}))

    with Recorder(), torch.enable_grad():
        step()
    return shapes


def gemm_flops(shapes: Counter[tuple[int, int, int, int]]) -> float:
    """Multiply-adds counted as two FLOPs."""
    return float(sum(2 * m * k * n * b * count for (m, k, n, b), count in shapes.items()))


def _best_seconds(fn: Any, repeats: int) -> float:
    fn()
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def _jax_gemm(a: Any, b: Any, inner: int) -> Any:
    """``inner`` products ``a @ b`` in one jitted XLA loop, as the JAX learner runs its GEMMs
    (one graph, no dispatch between them), returning a function that runs them once and waits.
    Each product's left operand moves by 1e-30 of the last product (its first column), so XLA
    cannot hoist a loop-invariant product out of the loop; that adds m x k additions to each
    product's 2 x m x k x n FLOPs, so for a matrix-vector shape (n = 1) the speed it gives is a
    lower bound."""
    from dmfbench.rl.jax_update import import_jax

    jax = import_jax()
    jnp = jax.numpy

    def products(x: Any, y: Any) -> Any:
        def body(_: Any, x: Any) -> Any:
            return x + jnp.matmul(x, y)[..., :1] * 1e-30

        return jax.lax.fori_loop(0, inner, body, x)

    run = jax.jit(products)
    a_j, b_j = jnp.asarray(a), jnp.asarray(b)
    return lambda: run(a_j, b_j).block_until_ready()


def gemm_speed(shape: tuple[int, int, int, int], repeats: int = 200) -> dict[str, float]:
    """Single-thread GFLOP/s of one GEMM shape in torch, in numpy and, where the jax extra is
    installed, in XLA (fp32), best of ``repeats`` (each a batch of products, so a product of
    microseconds is timed well).

    XLA is measured because the core's GEMM speed is the best any backend reaches, and the
    backends differ by core: on a Zen 5 with AVX-512, torch's MKL and numpy's OpenBLAS reached
    ~95-110 GFLOP/s at 256 x 256 x 256 while the JAX learner's whole update ran at ~150, 1.4x a
    roofline of torch and numpy alone (docs/PERFORMANCE.md)."""
    import importlib.util

    import numpy as np
    import torch

    m, k, n, b = shape
    inner = max(1, int(2e6 // max(1, m * k * n * b)))  # ~2 MFLOP-ops per timing at least
    a_t, b_t = torch.randn(b, m, k), torch.randn(b, k, n)
    out_t = torch.empty(b, m, n)
    a_n, b_n = a_t.numpy(), b_t.numpy()
    out_n = np.empty((b, m, n), dtype=np.float32)

    def torch_run() -> None:
        for _ in range(inner):
            torch.bmm(a_t, b_t, out=out_t) if b > 1 else torch.mm(a_t[0], b_t[0], out=out_t[0])

    def numpy_run() -> None:
        for _ in range(inner):
            np.matmul(a_n, b_n, out=out_n)

    flops = 2 * m * k * n * b * inner
    speeds = {"torch": flops / _best_seconds(torch_run, repeats) / 1e9,
              "numpy": flops / _best_seconds(numpy_run, repeats) / 1e9}
    if importlib.util.find_spec("jax") is not None:
        speeds["xla"] = flops / _best_seconds(_jax_gemm(a_n, b_n, inner), repeats) / 1e9
    return speeds


def measure(profile: str = "quick", method: str = "ddpg-her", updates: int = 100,
            overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """The update of ``method`` at ``profile``: its GEMMs and FLOPs, its time on a fixed batch
    (median of ``updates``), the roofline at its shapes and the share of it achieved."""
    import statistics

    import torch

    import dmfbench  # noqa: F401
    from dmfbench.rl.buffers import HerBuffer
    from dmfbench.rl.config import apply_overrides, get_profile
    from dmfbench.rl.ddpg import HerDDPG
    from dmfbench.rl.methods import parse_method
    from dmfbench.rl.normalize import NormalizerCallback
    from dmfbench.rl.training import build_model, make_env, untrained_primitives

    torch.set_num_threads(1)
    config = apply_overrides(get_profile(profile), overrides or {})
    parsed = parse_method(method)
    # Untrained primitives: the cost is the same.
    folders = untrained_primitives(config, None, parsed.n_primitives)
    env = make_env("push", "p1", config, mgr=parsed.uses_mgr, noise_std=config.mgr_noise_std,
                   seed=0)
    model = build_model(parsed, config, env, 0, folders)
    assert isinstance(model, HerDDPG)  # the update measured is DDPG's
    buffer = model.replay_buffer
    assert isinstance(buffer, HerBuffer)
    model.learn(max(config.learning_starts, 500), callback=NormalizerCallback())
    batch = buffer.sample(config.batch_size)
    # The GEMMs as the eager update runs them (a compiled graph runs the same ones).
    shapes = record_gemms(lambda: model.gradient_step(batch))
    if config.learner == "compiled":
        from dmfbench.rl.learners import compile_cache

        os.environ.setdefault("TORCHINDUCTOR_CACHE_DIR", str(compile_cache()))
        model.use_compiled_update()
        model.gradient_step(batch)  # compiles
    times = []
    if config.learner == "jax":
        # A cycle's updates run as one scan: time whole cycles (their copies to and from the
        # torch tensors included) on a fixed cycle of batches, and divide.
        from dmfbench.rl.ddpg import _BatchFeatures

        model.use_jax_update()
        n = config.updates_per_cycle
        stacked = buffer.sample_batches(config.batch_size, n)
        features = _BatchFeatures.of(model, stacked)
        model.jax_update(features, stacked, n)  # compiles
        for _ in range(max(3, updates // n)):
            start = time.perf_counter()
            model.jax_update(features, stacked, n)
            times.append((time.perf_counter() - start) / n)
    else:
        for _ in range(updates):
            start = time.perf_counter()
            model.gradient_step(batch)
            times.append(time.perf_counter() - start)
    t_update = statistics.median(times)
    speeds = {shape: gemm_speed(shape) for shape in shapes}
    roofline_s = sum(2 * m * k * n * b * count / (max(speeds[(m, k, n, b)].values()) * 1e9)
                     for (m, k, n, b), count in shapes.items())
    flops = gemm_flops(shapes)
    peak = gemm_speed((256, 256, 256, 1))
    return {"method": method, "learner": config.learner, "gemms": sum(shapes.values()),
            "mflop": flops / 1e6,
            "t_update_ms": t_update * 1e3, "achieved_gflops": flops / t_update / 1e9,
            "roofline_ms": roofline_s * 1e3, "roofline_gflops": flops / roofline_s / 1e9,
            "of_roofline": roofline_s / t_update,
            **{f"gemm256_{backend}_gflops": speed for backend, speed in peak.items()},
            "shapes": {f"{m}x{k}x{n}" + (f"x{b}" if b > 1 else ""): count
                       for (m, k, n, b), count in sorted(shapes.items())}}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", default="quick", choices=["smoke", "quick", "paper"])
    parser.add_argument("--method", default="ddpg-her")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args(argv)
    overrides = dict(item.split("=", 1) for item in args.set)
    row = measure(args.profile, args.method, overrides=overrides)
    for key, value in row.items():
        print(f"{key}: {value:.3f}" if isinstance(value, float) else f"{key}: {value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
