"""Grids on real worker processes and a real local Ray: completion, identical results on both
backends, skipping, retry after a killed worker, and a failing run that spares the others."""

from __future__ import annotations

import dataclasses
import io
import json
import os
import signal
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from dmfbench.cli import app
from dmfbench.experiments.backends import LocalBackend
from dmfbench.experiments.grid import GridSpec, plan, run_grid
from dmfbench.experiments.jobs import RecentRate
from dmfbench.experiments.primitives import is_complete
from dmfbench.experiments.status import status_rows, write_plan

from .conftest import TINY

GRID = GridSpec(methods=["ddpg-her", "dmf2-mgr"], tasks=["push"], envs=["env-1", "env-2"],
                seeds=[0], profile="smoke", overrides=TINY)


def _checkpoints(results: Path) -> dict[str, str]:
    return {p.parent.name: p.read_text() for p in sorted(results.glob("*/checkpoints.csv"))}


@pytest.fixture(scope="module")
def local_results(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The 2 x 2 grid run once on local worker processes."""
    results = tmp_path_factory.mktemp("local")
    jobs = plan(GRID, results)
    write_plan(jobs, results)
    outcomes = run_grid(jobs, LocalBackend(2))
    assert [o.state for o in outcomes] == ["done"] * 6, [o.reason for o in outcomes]
    return results


@pytest.mark.slow
def test_local_grid_completes_then_skips(local_results: Path) -> None:
    results = local_results
    assert len(_checkpoints(results)) == 4
    assert {r["state"] for r in status_rows(results)} == {"done"}
    # Every run is complete: the plan holds them alone (no primitive is needed any more).
    jobs = plan(GRID, results)
    assert [j.kind for j in jobs] == ["run", "run", "run", "run"]
    again = run_grid(jobs, LocalBackend(2))
    assert [o.state for o in again] == ["skipped"] * 4


@pytest.mark.slow
def test_two_calls_on_one_grid_each_report_the_whole_grids_progress(tmp_path: Path) -> None:
    """Two grid calls of one worker each on the same folder (one a core) share its jobs: each
    call's progress counts the steps the other trains and the jobs it completes, so each ends
    at its whole total and its ETA is the pair's (counting its own alone, a call whose jobs the
    other finished ended short of its total, and its ETA was about twice the truth)."""
    import threading

    grid = GridSpec(methods=["ddpg-her"], tasks=["push"], envs=["env-1", "env-2", "env-3"],
                    seeds=[0], profile="smoke", overrides=TINY)
    reports: dict[int, list[tuple[int, int]]] = {0: [], 1: []}
    states: dict[int, list[str]] = {}

    def call(i: int) -> None:
        jobs = plan(grid, tmp_path)
        outcomes = run_grid(jobs, LocalBackend(1),
                            on_progress=lambda done, total: reports[i].append((done, total)))
        states[i] = [o.state for o in outcomes]

    calls = [threading.Thread(target=call, args=(i,)) for i in (0, 1)]
    for thread in calls:
        thread.start()
        time.sleep(0.5)  # the second call finds the first's job locked
    for thread in calls:
        thread.join()
    assert all(s in ("done", "skipped") for i in states for s in states[i]), states
    trained = [sum(s == "done" for s in states[i]) for i in (0, 1)]
    assert sum(trained) == 3, states
    whole = sum(job.spec.config.checkpoint_steps()[-1] for job in plan(grid, tmp_path / "new"))
    for i in (0, 1):
        done, total = reports[i][-1]
        assert total == whole and done == total, (i, reports[i][-1], states[i])
        assert [d for d, _ in reports[i]] == sorted(d for d, _ in reports[i])  # never backwards


@pytest.mark.slow
def test_killed_worker_is_retried_and_failure_spares_others(tmp_path: Path) -> None:
    results = tmp_path / "faults"
    jobs = plan(GRID, results)
    # One run is given a primitive folder that does not exist: it must fail, alone.
    broken = jobs[-1]
    broken.primitive_dirs = [tmp_path / "nowhere", tmp_path / "nowhere2"]
    broken.depends_on = []
    events: list[tuple[str, str]] = []
    killed: dict[str, str] = {}

    class KillingBackend(LocalBackend):
        def start(self, job, resume):
            handle = super().start(job, resume)
            if job.kind == "run" and not killed and "ddpg-her" in job.spec.method:
                killed["job"] = job.key
                deadline = time.monotonic() + 120
                while not (job.folder / "state.json").exists() and handle.poll() is None:
                    assert time.monotonic() < deadline
                    time.sleep(0.05)
                os.kill(handle.pid, signal.SIGKILL)
            return handle

    outcomes = run_grid(jobs, KillingBackend(2), retries=1,
                        on_event=lambda state, job, detail: events.append((state, job.key)))
    states = {o.job.key: o.state for o in outcomes}
    assert states[broken.key] == "failed"
    assert "ModelFileError" in next(o.reason for o in outcomes if o.job.key == broken.key)
    assert (broken.folder / "errors.log").exists()
    assert all(s == "done" for k, s in states.items() if k != broken.key)
    assert ("retry", killed["job"]) in events
    assert is_complete(Path(killed["job"]))


def test_a_local_worker_trains_with_the_grids_code_whatever_pythonpath_names(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # Another dmfbench first on PYTHONPATH, as when a grid started with `python -m` in one
    # checkout has PYTHONPATH naming another: the worker must still import the grid's.
    other = tmp_path / "other" / "dmfbench"
    other.mkdir(parents=True)
    (other / "__init__.py").write_text("raise ImportError('the other checkout was imported')\n")
    monkeypatch.setenv("PYTHONPATH", str(other.parent))
    spec = GridSpec(methods=["ddpg-her"], tasks=["push"], envs=["env-1"], seeds=[0],
                    profile="smoke", overrides=TINY)
    outcomes = run_grid(plan(spec, tmp_path / "results"), LocalBackend(1), retries=0)
    assert [o.state for o in outcomes] == ["done"], [o.reason for o in outcomes]


def test_a_worker_refuses_a_job_that_other_code_planned(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    from dmfbench.experiments import worker
    from dmfbench.experiments.exits import ExitCode
    from dmfbench.experiments.provenance import code_digest, code_version

    spec = GridSpec(methods=["ddpg-her"], tasks=["push"], envs=["env-1"], seeds=[0],
                    profile="smoke", overrides=TINY)
    job = plan(spec, tmp_path / "results")[0]
    # The same version string, other files (a tree edited since its last commit, say).
    other = dataclasses.replace(job, planned_by={"version": code_version(),
                                                 "digest": "0123456789ab"})
    monkeypatch.setattr("sys.stdin", io.StringIO(other.to_json()))
    assert worker.main(["-"]) == ExitCode.FAILED
    error = capsys.readouterr().err
    assert "0123456789ab" in error and code_digest() in error
    assert not job.folder.exists() or not any(job.folder.iterdir())  # nothing trained
    # The grid's own code is taken.
    same = dataclasses.replace(job, planned_by=worker.planned_here())
    monkeypatch.setattr("sys.stdin", io.StringIO(same.to_json()))
    assert worker.main(["-"]) == ExitCode.OK
    assert is_complete(job.folder)


@pytest.fixture(scope="module")
def ray_local():
    ray = pytest.importorskip("ray", reason="the ray extra is not installed")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


@pytest.mark.slow
def test_ray_grid_matches_local(ray_local, local_results: Path, tmp_path: Path) -> None:
    from dmfbench.experiments.backends import RayBackend

    on_ray = tmp_path / "ray"
    # Driver storage: tasks train in temporary folders and return the files.
    outcomes = run_grid(plan(GRID, on_ray), RayBackend(None, storage="driver"))
    assert [o.state for o in outcomes] == ["done"] * 6, [o.reason for o in outcomes]
    assert _checkpoints(on_ray) == _checkpoints(local_results)
    record = json.loads(next(on_ray.glob("push_env-1_dmf2-mgr*/config.json")).read_text())
    assert record["status"] == "done"
    # All four runs complete: nothing needs the primitives, so the rerun plans the runs alone.
    assert [o.state for o in run_grid(plan(GRID, on_ray), RayBackend(None))] == ["skipped"] * 4


@pytest.mark.slow
def test_ray_shared_storage(ray_local, local_results: Path, tmp_path: Path) -> None:
    from dmfbench.experiments.backends import RayBackend

    small = GridSpec(methods=["ddpg-her"], tasks=["push"], envs=["env-1"], seeds=[0],
                     profile="smoke", overrides=TINY)
    outcomes = run_grid(plan(small, tmp_path), RayBackend(None, storage="shared"))
    assert [o.state for o in outcomes] == ["done"]
    assert _checkpoints(tmp_path) == {k: v for k, v in _checkpoints(local_results).items()
                                      if k.startswith("push_env-1_ddpg-her_")}


@pytest.mark.slow
def test_cli_grid_and_status(tmp_path: Path) -> None:
    args = ["grid", "--methods", "ddpg-her", "--tasks", "push", "--envs", "env-3", "--out",
            str(tmp_path), "--workers", "2"]
    for item in TINY:
        args += ["--set", item]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "1 done, 0 skipped, 0 failed" in result.output
    status = CliRunner().invoke(app, ["status", "--results", str(tmp_path)])
    assert status.exit_code == 0 and "1 done" in status.output
    bad = CliRunner().invoke(app, ["grid", "--methods", "ddpg-her,ppo", "--out", str(tmp_path)])
    assert bad.exit_code == 2 and "unknown method 'ppo'" in bad.output


def test_dry_run_prints_plan_and_cost_and_trains_nothing(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from dmfbench.cli import app

    result = CliRunner().invoke(app, ["grid", "--methods", "ddpg-her,dmf2-mgr", "--tasks", "push",
                                      "--envs", "env-1", "--seeds", "0,7", "--profile", "quick",
                                      "-o", str(tmp_path), "--dry-run", "--workers", "2"])
    assert result.exit_code == 0, result.output
    first = result.output.splitlines()[0]
    # 2 seeds x (ddpg-her + dmf2-mgr) runs of 100k; seed 0's two primitives are copied from the
    # shipped results/quick, seed 7's trained: 150k to 300k each (quick's competence rule).
    assert first.startswith("plan: 6 jobs (2 primitives), 1,000,000 env steps (at most: 2 "
                            "stop once competent): ~"), first
    assert "core-hours" in first and "on 2 workers" in first
    assert " s7: " in result.output and " s1: " not in result.output
    assert result.output.count("copied from") == 2 and result.output.count("to train") == 6
    assert not any(tmp_path.iterdir())


def test_seeds_take_a_count_a_list_or_a_range(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from dmfbench.cli import app
    from dmfbench.experiments.runs import parse_seeds

    assert parse_seeds("3") == [0, 1, 2] and parse_seeds("0,") == [0]
    assert parse_seeds("3-4") == [3, 4] and parse_seeds("0, 3-5") == [0, 3, 4, 5]
    for bad, why in (("4-3", "runs backwards"), ("3-", "'3-' is not a seed"),
                     ("0-2,2", "no repeats"), ("0", "must be at least 1")):
        with pytest.raises(ValueError, match=why):
            parse_seeds(bad)
    base = ["grid", "--methods", "ddpg-her", "--tasks", "push", "--envs", "env-1", "--profile",
            "quick", "-o", str(tmp_path), "--dry-run", "--seeds"]
    result = CliRunner().invoke(app, [*base, "3-4"])
    assert result.exit_code == 0, result.output
    assert " s3: " in result.output and " s4: " in result.output and " s2: " not in result.output
    backwards = CliRunner().invoke(app, [*base, "4-3"])
    assert backwards.exit_code == 2 and "range '4-3' runs backwards" in backwards.output
    assert not any(tmp_path.iterdir())


def test_seed_order_trains_the_whole_grid_at_one_seed_before_the_next(tmp_path: Path) -> None:
    """--order seed: seed 0 of every cell (its primitives just before its runs), then seed 1;
    the default order keeps a cell's seeds together, every primitive first; `grid` and
    `reproduce` take the same option. A bad order is a one-line error naming the valid ones, and
    nothing is written."""
    def order(name: str) -> list[tuple[str, str, int]]:
        grid = GridSpec(methods=["ddpg-her", "dmf2-mgr"], tasks=["push"], envs=["env-1", "env-2"],
                        seeds=[0, 1], profile="smoke", order=name)
        return [(j.kind, j.label if j.kind == "run" else j.spec.env, j.spec.seed)
                for j in plan(grid, tmp_path)]

    prims, arms = [("primitive", "p1"), ("primitive", "p2")], [("run", "ddpg-her"),
                                                                ("run", "dmf2-mgr")] * 2
    seed_first = order("seed")
    assert seed_first == [(*j, s) for s in (0, 1) for j in (*prims, *arms)]
    cell_first = order("cell")
    assert cell_first == [(*p, s) for s in (0, 1) for p in prims] + [
        (*a, s) for a in arms for s in (0, 1)]
    for command in ("grid", "reproduce"):  # reproduce plans its grid the same way
        base = [command, "--methods", "ddpg-her", "--tasks", "push", "--envs", "env-1,env-2",
                "--seeds", "2", "-o", str(tmp_path / "out"), "--dry-run", "--order"]
        result = CliRunner().invoke(app, [*base, "seed"])
        assert result.exit_code == 0, result.output
        planned = [line.split()[1:4] for line in result.output.splitlines()
                   if line.startswith("  run")]
        assert planned == [["push/env-1", "ddpg-her", "s0:"], ["push/env-2", "ddpg-her", "s0:"],
                           ["push/env-1", "ddpg-her", "s1:"], ["push/env-2", "ddpg-her", "s1:"]]
        bad = CliRunner().invoke(app, [*base, "env"])
        assert bad.exit_code == 2 and "--order 'env'; valid: cell, seed" in bad.output
        assert not (tmp_path / "out").exists()


def test_cost_estimate_prefers_rates_measured_on_this_cpu(tmp_path: Path) -> None:
    """A results folder carried to another machine holds rates several times apart: the plan
    reads those recorded on this machine's CPU when there are any, else all of them. The CPU is
    its model name and its core: a VM's "AMD EPYC" was a Zen 2 on one machine, a Zen 3 on the
    next, and a record of the same name on another core is not this CPU's."""
    import json

    from dmfbench.experiments.provenance import cpu_model, host_cpu
    from dmfbench.experiments.rates import measured_rates

    def timed(name: str, rate: float, host: dict | None) -> None:
        folder = tmp_path / name
        folder.mkdir()
        (folder / "config.json").write_text(json.dumps(
            {"method": "ddpg-her-mgr", "profile": "quick", **({"host": host} if host else {})}))
        (folder / "timing.csv").write_text(f"label,env_steps,wall_s,steps_per_s\n"
                                           f"200,100000,1.0,{rate}\n")

    timed("old-1", 50.0, None)
    timed("old-2", 60.0, {"cpu": "another CPU"})
    assert measured_rates(tmp_path, "quick") == ({"scratch": 55.0}, False)
    assert measured_rates(tmp_path, "paper") == ({}, False)
    other_core = "GenuineIntel family 6 model 1" if "AMD" in host_cpu()["cpu_id"] else \
        "AuthenticAMD family 23 model 1"
    timed("same-name", 70.0, {"cpu": cpu_model(), "cpu_id": other_core})
    assert measured_rates(tmp_path, "quick") == ({"scratch": 60.0}, False)
    timed("here", 200.0, host_cpu())
    assert measured_rates(tmp_path, "quick") == ({"scratch": 200.0}, True)


def test_cost_estimate_takes_the_rate_of_the_learner_a_job_will_train_with(
        tmp_path: Path) -> None:
    """Records that name their learner give rates per learner, and a job is costed at the rate
    of the one it will train with here; a learner no record names costs its kind's median."""
    import json

    from dmfbench.experiments.grid import estimate, planned_learner
    from dmfbench.experiments.provenance import host_cpu
    from dmfbench.experiments.rates import measured_rates

    grid = GridSpec(methods=["ddpg-her"], tasks=["push"], envs=["env-1"], seeds=[0],
                    profile="quick")
    job = plan(grid, tmp_path / "plan")[0]
    here = planned_learner(job)  # what `auto` means on this machine for a quick run
    other = "eager" if here != "eager" else "compiled"
    for name, rate, learner in (("a", 100.0, other), ("b", 300.0, here)):
        folder = tmp_path / name
        folder.mkdir()
        (folder / "config.json").write_text(json.dumps(
            {"method": "ddpg-her", "profile": "quick", "host": host_cpu(),
             "learner": learner}))
        (folder / "timing.csv").write_text(f"label,env_steps,wall_s,steps_per_s\n"
                                           f"200,100000,1.0,{rate}\n")
    rates, _ = measured_rates(tmp_path, "quick")
    assert rates == {"scratch": 200.0, f"scratch/{other}": 100.0, f"scratch/{here}": 300.0}
    cost = estimate([job], tmp_path, workers=1)
    assert cost.core_hours == pytest.approx(job.spec.config.checkpoint_steps()[-1] / 300 / 3600)


def test_status_costs_the_jobs_left_at_the_folders_measured_rates(tmp_path: Path) -> None:
    """``status`` gives the core-hours the jobs not done need at the rates of the folder's
    finished runs (per kind of run), as a grid costs its plan: finished jobs cost nothing."""
    import json

    from dmfbench.experiments.provenance import host_cpu
    from dmfbench.experiments.status import core_hours_left

    def entry(folder: str, method: str) -> dict:
        return {"kind": "run", "folder": folder, "task": "push", "env": "env-1",
                "method": method, "seed": 0, "total_env_steps": 100_000}

    for name, method, rate in (("a", "ddpg-her", 100.0), ("b", "dmf3-mgr", 50.0)):
        folder = tmp_path / name
        folder.mkdir()
        (folder / "config.json").write_text(json.dumps(
            {"status": "running", "method": method, "profile": "quick",
             "host": host_cpu()}))
        (folder / "timing.csv").write_text(f"label,env_steps,wall_s,steps_per_s\n"
                                           f"200,100000,1.0,{rate}\n")
        (folder / "state.json").write_text("{}")  # interrupted: still to train
    (tmp_path / "grid.json").write_text(json.dumps({"jobs": [
        entry("a", "ddpg-her"), entry("b", "dmf3-mgr"), entry("c", "ddpg-her-mgr"),
        entry("d", "dmf2-mgr")]}))
    left = core_hours_left(tmp_path, status_rows(tmp_path))
    assert left is not None
    hours, rates, here, scaled = left
    assert (rates, here, scaled) == ({"scratch": 100.0, "dmf": 50.0}, True, [])
    assert hours == pytest.approx(2 * (1_000 + 2_000) / 3600)
    # The command says it in its last line, and --json gives the same as data.
    text = CliRunner().invoke(app, ["status", "-r", str(tmp_path)])
    assert text.exit_code == 0
    assert text.output.strip().endswith(f"~{hours:.1f} core-hours")
    assert "this CPU's runs: dmf 50, scratch 100" in text.output
    summary = json.loads(CliRunner().invoke(app, ["status", "-r", str(tmp_path),
                                                  "--json"]).output)["summary"]
    assert summary["core_hours_left"] == pytest.approx(hours)
    assert (summary["rates"], summary["rates_from_this_cpu"]) == (rates, True)
    assert summary["states"] == {"interrupted": 2, "missing": 2}


def test_a_job_on_a_learner_its_kind_has_not_run_on_is_costed_at_the_learners_ratio(
        tmp_path: Path) -> None:
    """Seeds moved to a faster learner: scratch runs have trained on both learners, DMF only on
    the old one. A DMF job planned on the new learner is costed at DMF's old rate times the
    learners' ratio on scratch, not at DMF's old rate, and status says so; the plan names the
    learner each job will train with."""
    from dmfbench.experiments.grid import planned_learner
    from dmfbench.experiments.provenance import host_cpu
    from dmfbench.experiments.rates import costed_rate, rates_text
    from dmfbench.experiments.status import read_plan, summarize

    rates = {"scratch": 110.0, "scratch/compiled": 100.0, "scratch/jax": 120.0, "dmf": 50.0,
             "dmf/compiled": 50.0}
    rate, how = costed_rate(rates, "dmf", "jax")
    assert rate == pytest.approx(60.0) and how == "dmf on jax as on compiled x1.20"
    assert costed_rate(rates, "dmf", "compiled") == (50.0, "")
    assert costed_rate(rates, "tl", "jax") == (120.0, "")  # no TL run anywhere: the default
    assert costed_rate(rates, "dmf", None) == (50.0, "")  # a job that names no learner
    # How the plan and status print them: each kind's, then each learner's, then the scaling.
    assert rates_text(rates, ["dmf on jax as on compiled x1.20"]) == (
        "dmf 50 (compiled), scratch 110 (compiled 100, jax 120), dmf on jax as on compiled x1.20")

    for name, method, learner, rate in (("a", "ddpg-her", "compiled", 100.0),
                                        ("b", "ddpg-her", "jax", 120.0),
                                        ("c", "dmf3-mgr", "compiled", 50.0)):
        folder = tmp_path / name
        folder.mkdir()
        (folder / "config.json").write_text(json.dumps(
            {"status": "running", "method": method, "profile": "quick", "learner": learner,
             "host": host_cpu()}))
        (folder / "timing.csv").write_text(f"label,env_steps,wall_s,steps_per_s\n"
                                           f"200,100000,1.0,{rate}\n")
        (folder / "state.json").write_text("{}")  # interrupted: still to train
    (tmp_path / "grid.json").write_text(json.dumps({"jobs": [
        {"kind": "run", "folder": name, "task": "push", "env": "env-1", "method": method,
         "seed": 0, "total_env_steps": 100_000, **({"learner": "jax"} if name == "d" else {})}
        for name, method in (("a", "ddpg-her"), ("b", "ddpg-her"), ("c", "dmf3-mgr"),
                             ("d", "dmf3-mgr"))]}))
    summary = summarize(tmp_path, status_rows(tmp_path))
    assert summary.core_hours_left == pytest.approx(
        (100_000 / 100 + 100_000 / 120 + 100_000 / 50 + 100_000 / 60) / 3600)
    assert summary.rates_scaled == ["dmf on jax as on compiled x1.20"]
    text = CliRunner().invoke(app, ["status", "-r", str(tmp_path)]).output
    assert "tl " not in text and "dmf on jax as on compiled x1.20)" in text

    grid = GridSpec(methods=["ddpg-her"], tasks=["push"], envs=["env-1"], seeds=[0],
                    profile="quick")
    jobs = plan(grid, tmp_path / "planned")
    write_plan(jobs, tmp_path / "planned", learner_of=planned_learner)
    (entry,) = read_plan(tmp_path / "planned") or []
    assert entry["learner"] == planned_learner(jobs[0]) in ("eager", "compiled", "jax")


def test_arms_parse_as_reports_label_them() -> None:
    from dmfbench.rl.methods import parse_arm, split_arms

    text = "ddpg-her,dmf3-mgr[dmf_head=primitive],dmf3-mgr [dmf_critic_init=fused, dmf_terms=sum,fc]"
    arms = split_arms(text)
    assert arms == ["ddpg-her", "dmf3-mgr[dmf_head=primitive]",
                    "dmf3-mgr [dmf_critic_init=fused, dmf_terms=sum,fc]"]
    assert parse_arm(arms[0]) == ("ddpg-her", ())
    assert parse_arm(arms[2]) == ("dmf3-mgr", ("dmf_critic_init=fused", "dmf_terms=sum,fc"))
    for bad in ("dmf3-mgr[dmf_head=primitive", "dmf3-mgr[sum]", "dmf3-mgr[a=1]]"):
        with pytest.raises(ValueError, match="dmf3-mgr"):
            parse_arm(bad)


def test_grid_arms_are_separate_runs_sharing_primitives(tmp_path: Path) -> None:
    from dmfbench.experiments.grid import GridSpec, plan

    grid = GridSpec(methods=["dmf2-mgr", "dmf2-mgr[dmf_critic_init=primitive]",
                             "dmf2-mgr[dmf_terms=sum,fc]"],
                    tasks=["push"], envs=["env-1"], seeds=[0], profile="smoke")
    jobs = plan(grid, tmp_path)
    primitives = [j for j in jobs if j.kind == "primitive"]
    runs = [j for j in jobs if j.kind == "run"]
    assert len(primitives) == 2 and len(runs) == 3
    assert len({j.folder for j in runs}) == 3
    assert runs[1].spec.config.dmf_critic_init == "primitive"
    assert runs[2].spec.config.dmf_terms == ("sum", "fc")
    assert all(r.depends_on == runs[0].depends_on for r in runs)
    with pytest.raises(ValueError, match="dmf_critic_init"):
        plan(GridSpec(methods=["dmf2-mgr[dmf_critic_init=nope]"], tasks=["push"],
                      envs=["env-1"], seeds=[0]), tmp_path)


def test_algorithms_are_an_axis(tmp_path: Path) -> None:
    """--algos crosses every arm with each algorithm: own folders (named by their algorithm),
    own primitives, and report labels that tell them apart."""
    grid = GridSpec(methods=["ddpg-her", "dmf2-mgr"], tasks=["push"], envs=["env-1"], seeds=[0],
                    profile="smoke", algos=["ddpg", "sac"])
    runs = [j for j in plan(grid, tmp_path) if j.kind == "run"]
    assert [(j.spec.method, j.spec.config.algo) for j in runs] == [
        ("ddpg-her", "ddpg"), ("ddpg-her", "sac"), ("dmf2-mgr", "ddpg"), ("dmf2-mgr", "sac")]
    assert "_ddpg-her_s0_" in runs[0].folder.name and "_ddpg-her_sac_s0_" in runs[1].folder.name
    assert runs[1].label == "ddpg-her [algo=sac]"
    assert runs[2].depends_on != runs[3].depends_on  # SAC fuses SAC primitives
    runner = CliRunner()
    result = runner.invoke(app, ["grid", "--dry-run", "--algos", "td3", "--methods", "tl",
                                 "--tasks", "push", "--envs", "env-1", "-o", str(tmp_path)])
    assert result.exit_code == 0 and "tl [algo=td3]" in result.output
    bad = runner.invoke(app, ["run", "--method", "tl", "--algo", "ppo", "-o", str(tmp_path)])
    assert bad.exit_code == 2 and "ppo" in bad.output


def test_grid_takes_the_primitives_to_fuse(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["grid", "--dry-run", "--methods", "dmf2-mgr", "--tasks",
                                      "push", "--envs", "env-1", "--primitives", "p2,p3",
                                      "-o", str(tmp_path)])
    assert result.exit_code == 0, result.output
    assert "primitive push/p2" in result.output and "primitive push/p3" in result.output
    assert "primitive push/p1" not in result.output
    assert "dmf2-mgr [primitives=p2,p3]" in result.output


@pytest.mark.slow
def test_status_reads_exported_records(local_results: Path, tmp_path: Path) -> None:
    """A folder of exported records (no progress.json, no grid plan) still shows its env steps
    from the record and the arm's label, as shipped results and copied primitives are."""
    from dmfbench.experiments.rundir import RunFolder

    source = next(p.parent for p in sorted(local_results.glob("*/checkpoints.csv"))
                  if "dmf2-mgr" in p.parent.name)
    RunFolder(source).export_records(tmp_path / source.name)
    (row,) = status_rows(tmp_path)
    record = RunFolder(source).read_record()
    assert row["state"] == "done" and row["label"].startswith("dmf2-mgr")
    assert row["env_steps"] == max(record["checkpoint_env_steps"].values()) > 0


def test_status_keeps_every_job_of_a_grid_still_running(tmp_path: Path) -> None:
    """A grid started beside a running one writes a plan that keeps the first grid's jobs that
    have not started (queued, not missing) as well as its running one; once the first grid has
    ended, its jobs that never started are no longer listed."""
    from dmfbench.experiments.locks import folder_lock
    from dmfbench.experiments.status import GRIDS, running_grid

    first = plan(GridSpec(methods=["ddpg-her"], tasks=["push"], envs=["env-1", "env-2"],
                          seeds=[0], profile="smoke", overrides=TINY), tmp_path)
    second = plan(GridSpec(methods=["ddpg-her-mgr"], tasks=["push"], envs=["env-1"],
                           seeds=[0], profile="smoke", overrides=TINY), tmp_path)
    running, waiting = first
    with running_grid(first, tmp_path), folder_lock(running.folder):
        assert {r["state"] for r in status_rows(tmp_path)} == {"running", "queued"}
        write_plan(second, tmp_path)  # the second grid starts
        states = {r["folder"]: r["state"] for r in status_rows(tmp_path)}
        assert states == {str(second[0].folder): "missing", str(running.folder): "running",
                          str(waiting.folder): "queued"}
    assert not (tmp_path / GRIDS).exists()
    assert {r["folder"]: r["state"] for r in status_rows(tmp_path)}[str(waiting.folder)] \
        == "missing"
    write_plan(second, tmp_path)
    assert [r["folder"] for r in status_rows(tmp_path)] == [str(second[0].folder)]
    # A hand-edited plan's grid token names no lock file outside .grids.
    from dmfbench.experiments.status import grid_running

    (tmp_path / "x.lock").write_text("")
    assert not grid_running(tmp_path, "../x") and not grid_running(tmp_path, 7)


def test_status_keeps_a_concurrent_grids_running_jobs(tmp_path: Path) -> None:
    """Two grids on one results folder: the second plan keeps the first plan's job that is
    running now (its lock held), drops its others, and status shows the live rate."""
    import json

    from dmfbench.experiments.jobs import PROGRESS
    from dmfbench.experiments.locks import folder_lock

    first = plan(GridSpec(methods=["ddpg-her"], tasks=["push"], envs=["env-1", "env-2"],
                          seeds=[0], profile="smoke", overrides=TINY), tmp_path)
    write_plan(first, tmp_path)
    running, idle = first
    with folder_lock(running.folder):
        (running.folder / PROGRESS).write_text(json.dumps(
            {"env_steps": 100, "total_env_steps": 400, "steps_per_s": 50.0}))
        second = plan(GridSpec(methods=["ddpg-her-mgr"], tasks=["push"], envs=["env-1"],
                               seeds=[0], profile="smoke", overrides=TINY), tmp_path)
        write_plan(second, tmp_path)
        rows = {r["folder"]: r for r in status_rows(tmp_path)}
        assert set(rows) == {str(second[0].folder), str(running.folder)}
        assert rows[str(running.folder)]["state"] == "running"
        assert rows[str(running.folder)]["steps_per_s"] == 50.0
        assert rows[str(second[0].folder)]["steps_per_s"] is None
        shown = CliRunner().invoke(app, ["status", "--results", str(tmp_path)],
                                   env={"COLUMNS": "150"})
        assert shown.exit_code == 0 and "50/s, 0 min" in shown.output, shown.output
        # The whole grid's steps, and how long the rest takes at the running jobs' rate: the
        # running job's 100 of 400 and the other plan's job's 0 of its total.
        whole = 400 + second[0].spec.config.checkpoint_steps()[-1]
        assert f"env steps 100 of {whole}" in shown.output, shown.output
        assert "at the running jobs' 50 env steps/s together, the rest takes ~" \
            f"{(whole - 100) / 50 / 3600:.1f} h" in shown.output, shown.output
        # The first grid goes on to its next job after the second wrote its plan: status
        # still lists it, from the folder's own record.
        with folder_lock(idle.folder):
            idle_rows = {r["folder"]: r for r in status_rows(tmp_path)}
            assert idle_rows[str(idle.folder)]["state"] == "running"
            assert idle_rows[str(idle.folder)]["kind"] == "run"
    write_plan(second, tmp_path)  # nothing runs now: the plan is the last grid's alone
    assert [r["folder"] for r in status_rows(tmp_path)] == [str(second[0].folder)]
    assert str(idle.folder) not in json.dumps(status_rows(tmp_path))


def test_a_runs_rate_is_its_own_again_a_window_after_a_pause() -> None:
    now = [0.0]
    rate = RecentRate(window_s=300.0, clock=lambda: now[0])
    steps = 0
    for _ in range(60):  # ten minutes at 100 env steps/s, a report every 10 s
        now[0] += 10.0
        steps += 1000
        last = rate.update(steps)
    assert last == pytest.approx(100.0)
    now[0] += 900.0  # stopped for 15 minutes (kill -STOP), no reports
    now[0] += 10.0
    steps += 1000
    assert rate.update(steps) < 30.0  # the pause is in the window
    for _ in range(31):  # five minutes and more at 100/s again
        now[0] += 10.0
        steps += 1000
        last = rate.update(steps)
    assert last == pytest.approx(100.0)
    assert steps / now[0] < 70.0  # what the mean since the start still says
    assert len(rate.samples) <= 32  # the window, not the whole run, is kept


def test_status_says_how_long_a_quiet_running_job_has_been_silent(tmp_path: Path) -> None:
    """A running job that has not reported for 20 minutes (stopped, starved, hung): its last
    rate is not counted in the time left, and status says how long it has been quiet."""
    from dmfbench.experiments.jobs import PROGRESS
    from dmfbench.experiments.locks import folder_lock

    jobs = plan(GridSpec(methods=["ddpg-her"], tasks=["push"], envs=["env-1", "env-2"],
                         seeds=[0], profile="smoke", overrides=TINY), tmp_path)
    write_plan(jobs, tmp_path)
    quiet, busy = jobs
    with folder_lock(quiet.folder), folder_lock(busy.folder):
        for job in jobs:
            (job.folder / PROGRESS).write_text(json.dumps(
                {"env_steps": 100, "total_env_steps": 400, "steps_per_s": 50.0}))
        then = time.time() - 1200
        os.utime(quiet.folder / PROGRESS, (then, then))
        rows = {r["folder"]: r for r in status_rows(tmp_path)}
        assert rows[str(quiet.folder)]["state"] == "running"
        assert rows[str(quiet.folder)]["steps_per_s"] is None
        assert rows[str(quiet.folder)]["since_report_s"] >= 1200
        assert rows[str(busy.folder)]["steps_per_s"] == 50.0
        assert rows[str(busy.folder)]["since_report_s"] < 60
        shown = CliRunner().invoke(app, ["status", "--results", str(tmp_path)],
                                   env={"COLUMNS": "150"})
        assert shown.exit_code == 0, shown.output
        assert "no report for 20 min" in shown.output and "50/s, 0 min" in shown.output
        assert "at the running jobs' 50 env steps/s together" in shown.output, shown.output
        # By cell, a line a running job says the same under the table.
        cells = CliRunner().invoke(app, ["status", "--results", str(tmp_path), "--cells"],
                                   env={"COLUMNS": "150"})
        assert cells.exit_code == 0, cells.output
        running = [line for line in cells.output.splitlines() if line.startswith("running: ")]
        assert len(running) == 2, cells.output  # one line each, however long the label
        assert running[0].startswith("running: push/env-1 ddpg-her [")
        assert running[0].endswith("] s0 100/400, no report for 20 min")
        assert running[1].startswith("running: push/env-2 ddpg-her [")
        assert running[1].endswith("] s0 100/400, 50/s, 0 min")


def test_a_runs_rate_is_what_it_held_for_half_its_training_not_its_slowed_whole() -> None:
    """A run slowed for one stretch (a CI run beside it) is costed at its median stretch between
    trained checkpoints, not at its rate over the whole run; one trained checkpoint: its rate."""
    from dmfbench.experiments.rates import run_rate

    def timing(*rows: tuple[int, float]) -> str:  # (env steps, training seconds so far)
        lines = [f"{i},{steps},{s + 9.0},{steps / s if s else 0.0}"
                 for i, (steps, s) in enumerate(rows)]
        return "label,env_steps,wall_s,steps_per_s\n" + "\n".join(lines) + "\n"

    # 100 env steps/s, then one stretch at 20 (shared), then 100 again.
    slowed = timing((0, 0.0), (1000, 10.0), (2000, 20.0), (3000, 70.0), (4000, 80.0),
                    (5000, 90.0))
    assert run_rate(slowed).steps_per_s == pytest.approx(100.0)
    assert run_rate(slowed).env_steps == 5000
    assert 5000 / 90.0 < 60  # what the last row's rate, over the whole run, would say
    assert run_rate(timing((0, 0.0), (1000, 20.0))).steps_per_s == pytest.approx(50.0)
    assert run_rate(timing((0, 0.0))) == (0.0, 0)


def test_a_young_run_moves_its_kinds_rate_by_the_share_of_training_behind_it(
        tmp_path: Path) -> None:
    """A kind's rate is the median of its runs weighted by the env steps each has trained: a
    running run two checkpoints in (50k env steps at 200/s) beside a finished run (600k at 100)
    leaves the kind at 100, where the plain median of the two would say 150; runs of one
    budget weigh alike, as the plain median does."""
    import json

    from dmfbench.experiments.rates import measured_rates, weighted_median

    def timed(name: str, rate: float, *steps: int) -> None:
        folder = tmp_path / name
        folder.mkdir()
        (folder / "config.json").write_text(json.dumps({"method": "dmf3-mgr",
                                                        "profile": "quick"}))
        rows = [f"{i},{n},{n / rate},{rate}" for i, n in enumerate(steps, 1)]
        (folder / "timing.csv").write_text("label,env_steps,wall_s,steps_per_s\n"
                                           + "\n".join(rows) + "\n")

    timed("finished", 100.0, *range(50_000, 600_001, 50_000))
    timed("running", 200.0, 25_000, 50_000)
    assert measured_rates(tmp_path, "quick") == ({"dmf": 100.0}, False)
    timed("finished-2", 300.0, *range(50_000, 600_001, 50_000))
    assert measured_rates(tmp_path, "quick") == ({"dmf": 200.0}, False)
    assert weighted_median([(1.0, 1), (4.0, 1)]) == 2.5
    assert weighted_median([(4.0, 1), (1.0, 1), (9.0, 1)]) == 4.0
    assert weighted_median([(1.0, 3), (4.0, 1)]) == 1.0
