"""A hostile results folder, table-driven: each record file of a finished and of a partial run
(and the grid's plan) is replaced by something no dmfbench wrote (a FIFO, a link to a device, a
folder, JSON nested 100,000 deep, a file too large, values of the wrong types) and every command
that reads folders is run on it. Each must finish within a time bound with exit 0, 2 (a one-line
error) or 3 (finished, some folders skipped and named), never a traceback, and never write or
delete anything outside the folders it was given."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import signal
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from dmfbench.cli import app
from dmfbench.experiments.runs import execute
from dmfbench.experiments.spec import make_spec

from .conftest import TINY

runner = CliRunner()
TIME_BOUND_S = 60


@pytest.fixture(scope="module")
def pristine(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A results folder with two finished runs, a partial one and a grid plan."""
    root = tmp_path_factory.mktemp("pristine")
    results = root / "results"
    for seed in (0, 1):
        execute(make_spec("ddpg-her", "push", "env-1", seed, "smoke", TINY), results,
                log=lambda _: None)
    spec = make_spec("ddpg-her", "push", "env-1", 2, "smoke", [*TINY, "epoch_steps=4"])

    class Stop(Exception):
        pass

    def stop(_: str, steps: int, total: int) -> None:
        if list(results.glob("*_s2_*/state.json")) and steps > total // 2:
            raise Stop

    with pytest.raises(Stop):
        execute(spec, results, progress=stop, log=lambda _: None)
    plan = [{"kind": "run", "folder": p.name, "task": "push", "env": "env-1",
             "method": "ddpg-her", "seed": int(p.name.split("_s")[1][0]), "total_env_steps": 400}
            for p in sorted(results.glob("push_*"))]
    (results / "grid.json").write_text(json.dumps({"jobs": plan}))
    from dmfbench.experiments.backends import InProcessBackend
    from dmfbench.experiments.grid import plan_primitives, run_grid

    jobs = plan_primitives(results, "push", ["p1"], "smoke", [0], spec.config)
    backend = InProcessBackend(log=lambda _: None)
    backend.raise_failure(run_grid(jobs, backend, retries=0, poll_s=0.0))
    return results


def _folder(results: Path, seed: int | str) -> Path:
    if seed == "p1":
        return next(results.glob("primitives/push/p1/*"))
    return next(results.glob(f"push_env-1_ddpg-her_s{seed}_*"))


def _deep(path: Path) -> None:
    path.unlink(missing_ok=True)
    path.write_text("[" * 100_000)


def _fifo(path: Path) -> None:
    path.unlink(missing_ok=True)
    os.mkfifo(path)


def _device(path: Path) -> None:
    path.unlink(missing_ok=True)
    path.symlink_to("/dev/zero")


def _folder_instead(path: Path) -> None:
    path.unlink(missing_ok=True)
    path.mkdir()


def _huge(path: Path) -> None:
    with path.open("wb") as handle:
        handle.truncate(40 << 20)  # sparse: 40 MB of zeros on no disk


def _edit(**changes: object) -> Callable[[Path], None]:
    def edit(path: Path) -> None:
        data = json.loads(path.read_text())
        for key, value in changes.items():
            if "." in key:
                outer, inner = key.split(".")
                data[outer][inner] = value
            else:
                data[key] = value
        path.write_text(json.dumps(data))
    return edit


SPECIAL = {"fifo": _fifo, "device": _device, "folder": _folder_instead, "deep": _deep,
           "huge": _huge}
# (which file, of which run) -> mutations beyond the special files
TARGETS: dict[str, tuple[int | str | None, str, dict[str, Callable[[Path], object]]]] = {
    "finished config.json": (1, "config.json", {
        "checkpoint_env_steps x": _edit(checkpoint_env_steps={"50": "x"}),
        "seed 1e30": _edit(seed=1e30), "config list": _edit(config=[1, 2]),
        "no config": lambda p: _edit()(p) or p.write_text(json.dumps(
            {k: v for k, v in json.loads(p.read_text()).items() if k != "config"})),
        "planned null": _edit(planned_env_steps=None), "host text": _edit(host="x")}),
    "finished manifest.json": (1, "manifest.json", {
        "outside name": _edit(**{"files": {"../../x": {"size": 1, "sha256": "0" * 64}}})}),
    "finished checkpoints.csv": (1, "checkpoints.csv", {}),
    "partial config.json": (2, "config.json", {
        "planned list": _edit(planned_env_steps=[1]),
        "planned 1e400": lambda p: p.write_text(p.read_text().replace(
            '"planned_env_steps": {', '"planned_env_steps": {"9": 1e400, ', 1))}),
    "partial progress.json": (2, "progress.json", {
        "steps null": lambda p: p.write_text('{"env_steps": null, "steps_per_s": [1]}')}),
    "partial state.json": (2, "state.json", {
        "folder outside": lambda p: p.write_text('{"folder": "../../x", "label": 1}'),
        "types": lambda p: p.write_text('{"folder": 3, "label": "a", "sha256": []}')}),
    "primitive config.json": ("p1", "config.json", {
        "steps text": _edit(checkpoint_env_steps={"1": "x"}),
        "config text": _edit(config="x"), "seed list": _edit(seed=[1]),
        "stop inf": _edit(**{"config.stop_success": 1e400})}),
    "primitive checkpoints.csv": ("p1", "checkpoints.csv", {}),
    "grid.json": (None, "grid.json", {
        "folder outside": lambda p: p.write_text(json.dumps({"jobs": [
            {"kind": "run", "folder": "../../x", "task": "push", "env": "env-1",
             "method": "ddpg-her", "seed": 0, "total_env_steps": 1}]}))}),
}
CASES = [(target, name) for target, (_, _, extra) in TARGETS.items()
         for name in [*SPECIAL, *extra]]


def _tree_digest(root: Path) -> dict[str, str]:
    out = {}
    for path in sorted(root.rglob("*")):
        if path.is_file() and not path.is_symlink():
            out[str(path.relative_to(root))] = hashlib.sha256(path.read_bytes()).hexdigest()
    return out


@contextlib.contextmanager
def _time_bound() -> Iterator[None]:
    """Fail a command that hangs instead of hanging the suite."""
    def timeout(*_: object) -> None:
        raise TimeoutError(f"a command ran past {TIME_BOUND_S} s")

    previous = signal.signal(signal.SIGALRM, timeout)
    signal.alarm(TIME_BOUND_S)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


@pytest.fixture
def alarm() -> Iterator[None]:
    with _time_bound():
        yield


def _commands(results: Path, out: Path, figures: bool = True) -> dict[str, list[str]]:
    """Every command that reads folders; the report without its figures where the damage is
    to files, not values (the figures are drawn from the runs that passed reading, as the
    tables are, and drawing them is most of a report's time)."""
    finished = _folder(results, 1)
    return {
        "status": ["status", "-r", str(results)],
        "status --json": ["status", "-r", str(results), "--json"],
        "report": ["report", "-r", str(results), "-o", str(out / "report"),
                   *([] if figures else ["--no-figures"])],
        "primitives list": ["primitives", "list", "-r", str(results)],
        "export": ["export", "-r", str(results), "-o", str(out / "export")],
        "evaluate": ["evaluate", "--run", str(finished), "-n", "1"],
        "grid --dry-run": ["grid", "--methods", "ddpg-her", "--tasks", "push", "--envs", "env-1",
                           "--seeds", "3", "--profile", "smoke", "-o", str(results), "--dry-run",
                           *[x for item in TINY for x in ("--set", item)]],
    }


@pytest.mark.slow
@pytest.mark.parametrize(("target", "mutation"), CASES, ids=[f"{t}: {m}" for t, m in CASES])
def test_a_hostile_file_never_breaks_a_command(pristine: Path, tmp_path: Path, target: str,
                                               mutation: str, alarm: None) -> None:
    results = tmp_path / "results"
    shutil.copytree(pristine, results, symlinks=True)
    seed, name, extra = TARGETS[target]
    path = (results if seed is None else _folder(results, seed)) / name
    (SPECIAL | extra)[mutation](path)
    sentinel = tmp_path / "sentinel"
    sentinel.mkdir()
    (sentinel / "precious.txt").write_text("precious")
    before = _tree_digest(sentinel)
    out = tmp_path / "out"
    for command, args in _commands(results, out, figures=mutation not in SPECIAL).items():
        result = runner.invoke(app, args)
        where = f"{command} on {target} ({mutation}): exit {result.exit_code}\n{result.output}"
        assert result.exit_code in (0, 2, 3), where + repr(result.exception)
        assert "Traceback" not in result.output, where
        if result.exit_code == 2:
            lines = [ln for ln in result.output.splitlines() if ln.strip()]
            assert lines and lines[-1].startswith("error:"), where
        if command == "report" and target.startswith("finished"):
            # The damaged run is skipped and named; the other one is reported.
            assert result.exit_code == 3 and _folder(results, 1).name in result.output, where
    assert _tree_digest(sentinel) == before
    # Nothing was created next to the results folder but what the commands were told to write.
    assert sorted(p.name for p in tmp_path.iterdir()) in (
        ["out", "results", "sentinel"], ["results", "sentinel"])


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory: pytest.TempPathFactory) -> str:
    """The checkpoints of the partial run's spec trained without interruption."""
    spec = make_spec("ddpg-her", "push", "env-1", 2, "smoke", [*TINY, "epoch_steps=4"])
    folder, _ = execute(spec, tmp_path_factory.mktemp("uninterrupted"), log=lambda _: None)
    return (folder / "checkpoints.csv").read_text()


PARTIAL_FILES = ("config.json", "progress.json", "state.json", "checkpoints.csv", "timing.csv")
RUN_CASES = [(name, mutation) for name in PARTIAL_FILES for mutation in SPECIAL]


@pytest.mark.slow
@pytest.mark.parametrize(("name", "mutation"), RUN_CASES, ids=[f"{n}: {m}" for n, m in RUN_CASES])
def test_run_on_a_hostile_partial_folder_finishes_with_the_right_result(
        pristine: Path, uninterrupted: str, tmp_path: Path, name: str, mutation: str,
        alarm: None) -> None:
    """``run`` continues a partial run whose files were replaced: it resumes where what it
    continues from verifies, trains the folder again where not, or stops with a one-line error;
    a run it finishes equals the uninterrupted one."""
    results = tmp_path / "results"
    shutil.copytree(pristine, results, symlinks=True)
    SPECIAL[mutation](_folder(results, 2) / name)
    sets = [x for item in [*TINY, "epoch_steps=4"] for x in ("--set", item)]
    result = runner.invoke(app, ["run", "-m", "ddpg-her", "-t", "push", "-e", "env-1",
                                 "--profile", "smoke", "--seed", "2", "-o", str(results), *sets])
    where = f"run with {name} ({mutation}): exit {result.exit_code}\n{result.output}"
    assert result.exit_code in (0, 2), where + repr(result.exception)
    assert "Traceback" not in result.output, where
    if result.exit_code == 0:
        done = [p for p in results.glob("push_env-1_ddpg-her_s2_*") if ".corrupt-" not in p.name]
        assert (done[0] / "checkpoints.csv").read_text() == uninterrupted, where
    else:
        lines = [ln for ln in result.output.splitlines() if ln.strip()]
        assert lines[-1].startswith("error:") and _folder(results, 2).name in lines[-1], where


# ------------------------------------------------------------------------------ the fuzzer

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

# Every record file of the finished run (seed 1), the partial run (seed 2), the primitive and
# the plan; the snapshot's parts and the MJCF cache are added where they exist.
_FUZZ_FILES = [(1, n) for n in ("config.json", "checkpoints.csv", "timing.csv", "manifest.json",
                                "model.json")] + \
    [(2, n) for n in ("config.json", "checkpoints.csv", "progress.json", "state.json")] + \
    [("p1", n) for n in ("config.json", "checkpoints.csv", "manifest.json")] + \
    [(None, "grid.json")] + [(2, "state-snapshot"), ("cache", "mjcf")]

_json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-2**70, 2**70) |
    st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=12),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner,
                                                                 max_size=3),
    max_leaves=8)


@st.composite
def _mutations(draw: st.DrawFn) -> tuple[object, str, str, object, bool]:
    owner, name = draw(st.sampled_from(_FUZZ_FILES))
    # Resealed: the manifest recomputed over the mutated files, as a folder's forger would, so
    # that what is read past the manifest (each record field) meets the mutation too.
    resealed = owner in (1, "p1") and name != "manifest.json" and draw(st.booleans())
    kind = draw(st.sampled_from(["bytes", "truncate", "json value", "csv cell"]))
    payload: object
    if kind == "bytes":
        payload = draw(st.binary(max_size=64))
    elif kind == "truncate":
        payload = draw(st.floats(0.0, 1.0))
    elif kind == "json value":
        payload = (draw(st.integers(0, 40)), draw(_json_values))
    else:
        payload = (draw(st.integers(0, 40)), draw(st.sampled_from(
            ["", "nan", "inf", "-1", "1.5", "1e400", "x", "2147483648", "0", ",", '"'])))
    return owner, name, kind, payload, resealed


def _target_files(results: Path, owner: object, name: str) -> list[Path]:
    if owner == "cache":
        from dmfbench.envs.mjcf import cache_dir

        return sorted(cache_dir().glob("push-env-1-*.xml"))
    base = results if owner is None else _folder(results, owner)  # type: ignore[arg-type]
    if name == "state-snapshot":
        return sorted(p for p in base.glob("state-*/*") if p.is_file())
    return [base / name] if (base / name).is_file() else []


def _mutate(path: Path, kind: str, payload: Any) -> None:  # payload: what `kind` takes
    data = path.read_bytes()
    if kind == "bytes":
        path.write_bytes(payload)
    elif kind == "truncate":
        path.write_bytes(data[: int(len(data) * payload)])
    elif kind == "json value":
        index, value = payload
        try:
            record = json.loads(data)
        except ValueError:
            path.write_bytes(json.dumps(value).encode())
            return
        slots = _json_slots(record)
        if slots:
            container, key = slots[index % len(slots)]
            container[key] = value
            path.write_text(json.dumps(record))
        else:
            path.write_text(json.dumps(value))
    else:
        index, cell = payload
        lines = data.decode("utf-8", "replace").splitlines()
        if len(lines) > 1:
            row = 1 + index % (len(lines) - 1)
            cells = lines[row].split(",")
            cells[index % len(cells)] = cell
            lines[row] = ",".join(cells)
        path.write_text("\n".join(lines) + "\n")


def _json_slots(value: object) -> list[tuple[object, object]]:
    out: list[tuple[object, object]] = []
    stack = [value]
    while stack:
        item = stack.pop()
        pairs = (item.items() if isinstance(item, dict) else
                 enumerate(item) if isinstance(item, list) else ())
        for key, child in pairs:
            out.append((item, key))
            stack.append(child)
    return out


def _domain_problems(out: Path) -> list[str]:
    """Values a report published outside their domain."""
    import csv

    problems = []
    for path in out.rglob("table.csv"):
        for row in csv.DictReader(path.open()):
            for key, value in row.items():
                if "success" in (key or "") and value not in ("", None):
                    number = float(value)
                    if not 0.0 <= number <= 1.0:
                        problems.append(f"{path.name}: {key} {value}")
    return problems


@pytest.mark.slow
@settings(max_examples=int(os.environ.get("DMFBENCH_FUZZ_EXAMPLES", "30")), deadline=None,
          derandomize=os.environ.get("DMFBENCH_FUZZ_EXAMPLES") is None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(mutation=_mutations())
def test_fuzzed_records_never_break_a_command(pristine: Path, tmp_path_factory: pytest.TempPathFactory,
                                              mutation: tuple[object, str, str, object, bool]
                                              ) -> None:
    from dmfbench.experiments.rundir import RunFolder

    owner, name, kind, payload, resealed = mutation
    tmp = tmp_path_factory.mktemp("fuzz")
    results = tmp / "results"
    shutil.copytree(pristine, results, symlinks=True)
    for path in _target_files(results, owner, name):
        _mutate(path, kind, payload)
    if resealed:
        RunFolder(_folder(results, owner)).write_manifest()  # type: ignore[arg-type]
    sentinel = tmp / "sentinel"
    sentinel.mkdir()
    (sentinel / "precious.txt").write_text("precious")
    before = _tree_digest(sentinel)
    out = tmp / "out"
    commands = _commands(results, out)
    sets = [x for item in [*TINY, "epoch_steps=4"] for x in ("--set", item)]
    commands["run"] = ["run", "-m", "ddpg-her", "-t", "push", "-e", "env-1", "--profile",
                       "smoke", "--seed", "2", "-o", str(results), *sets]
    with _time_bound():
        for command, args in commands.items():
            result = runner.invoke(app, args)
            where = f"{command} after {kind} of {owner}/{name}{' (resealed)' * resealed}: " \
                    f"exit {result.exit_code}\n" \
                    f"{result.output}"
            assert result.exit_code in (0, 2, 3), where + repr(result.exception)
            assert "Traceback" not in result.output, where
    assert not _domain_problems(out)
    assert _tree_digest(sentinel) == before
    assert sorted(p.name for p in tmp.iterdir()) in (["out", "results", "sentinel"],
                                                     ["results", "sentinel"])
