"""The command line through Typer's CliRunner: listings, specs and clear errors."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from dmfbench import __version__
from dmfbench.cli import app

runner = CliRunner()


def test_version() -> None:
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0 and __version__ in result.output


def test_envs_list_json_has_suite() -> None:
    result = runner.invoke(app, ["envs", "list", "--json"])
    assert result.exit_code == 0
    rows = json.loads(result.output)
    for task in ("push", "slide"):
        names = {r["name"] for r in rows if r["task"] == task}
        assert {"p1", "p2", "p3", "env-1", "env-2", "env-3"} <= names
    assert all(r["gym_id"].startswith("dmfbench/") for r in rows)


def test_envs_show_dims() -> None:
    result = runner.invoke(app, ["envs", "show", "env-3", "--task", "push", "--json"])
    assert result.exit_code == 0
    info = json.loads(result.output)
    assert info["observation_dims"]["observation"] == [25]
    assert info["action_dims"] == [4]
    assert len(info["obstacle_positions"]) == 2


def test_bad_env_name() -> None:
    result = runner.invoke(app, ["envs", "show", "env-9", "--task", "push"])
    assert result.exit_code == 2
    assert "unknown env 'env-9'" in result.output and "env-1" in result.output


def test_bad_task() -> None:
    from dmfbench.envs import TASK_SPECS

    result = runner.invoke(app, ["envs", "list", "--task", "stack"])
    assert result.exit_code == 2
    # Every registered task is listed, whole (not a prefix of the list).
    assert f"valid: {', '.join(TASK_SPECS)}" in result.output.splitlines()[-1]


def test_help_has_examples() -> None:
    for command in (["envs", "list"], ["envs", "render"], ["run"], ["methods", "list"],
                    ["primitives", "train"]):
        result = runner.invoke(app, [*command, "--help"])
        assert result.exit_code == 0 and "Example" in result.output


def test_envs_xml_check_passes() -> None:
    result = runner.invoke(app, ["envs", "xml"])
    assert result.exit_code == 0 and "up to date" in result.output


def test_methods_list() -> None:
    result = runner.invoke(app, ["methods", "list"])
    assert result.exit_code == 0
    for name in ("ddpg-her", "ddpg-her-mgr", "tl", "tl-mgr", "dmf2-mgr", "dmf3-mgr"):
        assert name in result.output


def test_run_unknown_method_and_too_many_primitives(tmp_path) -> None:
    result = runner.invoke(app, ["run", "--method", "ppo", "--out", str(tmp_path)])
    assert result.exit_code == 2 and "unknown method 'ppo'" in result.output
    result = runner.invoke(app, ["run", "--method", "dmf7-mgr", "--out", str(tmp_path)])
    assert result.exit_code == 2 and "needs 7 primitives" in result.output
    result = runner.invoke(app, ["run", "--method", "ddpg-her", "--profile", "huge",
                                 "--out", str(tmp_path)])
    assert result.exit_code == 2 and "valid: smoke, quick, slide, paper" in result.output
    result = runner.invoke(app, ["run", "--method", "ddpg-her", "--set", "gama=0.9",
                                 "--out", str(tmp_path)])
    assert result.exit_code == 2 and "unknown key" in result.output
    assert list(tmp_path.iterdir()) == []


def test_grid_options_out_of_range_or_empty_are_one_line_errors(tmp_path) -> None:
    """--workers 0 once meant every core, --retries -1 no retry, --methods , a grid of nothing,
    silently: each is now an error naming the option and what is valid, from a dry run as from
    a real one, and nothing is written."""
    grid = ["grid", "--methods", "ddpg-her", "--tasks", "push", "--envs", "env-1", "--out",
            str(tmp_path)]
    for extra, message in ((["--workers", "0"], "--workers 0: give 1 to 4096"),
                           (["--retries", "-1"], "--retries -1: give 0 (no retry) to 100"),
                           (["--gpus-per-run", "-0.5"], "--gpus-per-run -0.5: give 0 to 64"),
                           (["--gpus-per-run", "inf"], "--gpus-per-run inf: give 0 to 64"),
                           (["--address", "auto"], "--address is an option of --backend ray"),
                           (["--ray-storage", "nfs"], "--ray-storage 'nfs'; valid: driver, shared"),
                           (["--backend", "slurm"], "--backend 'slurm'; valid: local, ray")):
        for dry in ([], ["--dry-run"]):
            result = runner.invoke(app, [*grid, *extra, *dry])
            assert result.exit_code == 2 and message in result.output, (extra, result.output)
            assert len(result.output.strip().splitlines()) == 1, result.output
    for option in ("--methods", "--tasks", "--envs", "--algos"):
        for empty in (",", ""):
            result = runner.invoke(app, [*grid, option, empty, "--dry-run"])
            assert result.exit_code == 2 and f"{option}: names nothing" in result.output
    for twice in (["--methods", "ddpg-her,ddpg-her"], ["--seeds", "0,0"]):
        result = runner.invoke(app, [*grid, *twice, "--dry-run"])
        assert result.exit_code == 2 and ("twice" in result.output or "no repeats" in result.output), \
            result.output
    for command in (["run", "-m", "ddpg-her", "-o", ""], ["report", "-o", ""],
                    ["status", "-r", ""], ["grid", "-o", "", "--dry-run"],
                    ["evaluate", "--run", ""]):
        result = runner.invoke(app, command)
        assert result.exit_code == 2 and "empty; name a file or folder" in result.output, \
            (command, result.output)
    for command in (["demo", "--out", str(tmp_path / "demo")],
                    ["primitives", "train", "--out", str(tmp_path)]):
        result = runner.invoke(app, [*command, "--workers", "-2"])
        assert result.exit_code == 2 and "--workers -2: give 1 to 4096" in result.output
    assert list(tmp_path.iterdir()) == []


def test_envs_show_is_a_rounded_table() -> None:
    result = runner.invoke(app, ["envs", "show", "env-3", "--task", "push"])
    assert result.exit_code == 0
    assert "obstacles[0].xy" in result.output and "table_contact_friction" in result.output
    assert "1.4830999999999999" not in result.output and "1.483" in result.output


def test_user_text_is_never_rich_markup(tmp_path) -> None:
    """Brackets in what a user typed are printed as typed, never parsed as markup (where
    ``[/x]`` would crash the error printer and ``[dmf_head=primitive]`` would vanish)."""
    result = runner.invoke(app, ["run", "--method", "dmf2[/oops]", "-o", str(tmp_path)])
    assert result.exit_code == 2
    assert "dmf2[/oops]" in result.output and "Traceback" not in result.output
    plan = {"jobs": [{"kind": "run", "folder": str(tmp_path / "x"), "task": "push",
                      "env": "env-1", "method": "dmf2-mgr", "label": "dmf2-mgr [dmf_head=primitive]",
                      "seed": 0, "total_env_steps": 10}]}
    (tmp_path / "grid.json").write_text(json.dumps(plan))
    result = runner.invoke(app, ["status", "-r", str(tmp_path)], terminal_width=200)
    assert result.exit_code == 0, result.output
    assert "[dmf_head=" in result.output and "…" not in result.output


def test_control_characters_from_a_folder_never_reach_the_terminal(tmp_path) -> None:
    """Names read from a folder someone handed you (a plan's labels, a run folder's name) are
    printed with their control characters shown as escapes: an ESC could clear the screen, set
    the terminal's title or recolour what follows."""
    plan = {"jobs": [{"kind": "run", "folder": "x", "task": "push\x1b[2J", "env": "env-1",
                      "method": "ddpg-her", "label": "ddpg-her\x1b]0;owned\x07\u202e", "seed": 0,
                      "total_env_steps": 10}]}
    (tmp_path / "grid.json").write_text(json.dumps(plan))
    result = runner.invoke(app, ["status", "-r", str(tmp_path)], terminal_width=200)
    assert result.exit_code == 0, result.output
    assert "push\\x1b[2J/env-1 ddpg-her\\x1b]0;owned\\x07\\u202e s0" in result.output
    (tmp_path / "run\x1b[31m").mkdir()  # a folder with a record but no manifest: left out
    (tmp_path / "run\x1b[31m" / "config.json").write_text("{}")
    result = runner.invoke(app, ["export", "-r", str(tmp_path), "-o", str(tmp_path / "out")])
    assert "left out run\\x1b[31m: " in result.output, result.output
    assert not any(c in result.output for c in "\x1b\x07\u202e")


def test_status_names_each_job_on_one_line_in_80_columns(tmp_path) -> None:
    """``status`` writes a job as the grid's log does (``push/env-1 <arm> s0``), whole on one line
    of an 80-column terminal."""
    plan = {"jobs": [{"kind": "run", "folder": str(tmp_path / "x"), "task": "push",
                      "env": "env-1", "method": "dmf3-mgr",
                      "label": "dmf3-mgr [dmf_critic_init=primitive]", "seed": 2,
                      "total_env_steps": 100000},
                     {"kind": "primitive", "folder": str(tmp_path / "p"), "task": "push",
                      "env": "p1", "method": "ddpg-her-mgr", "seed": 2,
                      "total_env_steps": 300000}]}
    (tmp_path / "grid.json").write_text(json.dumps(plan))
    result = runner.invoke(app, ["status", "-r", str(tmp_path)], terminal_width=80)
    assert result.exit_code == 0, result.output
    assert "push/env-1 dmf3-mgr [dmf_critic_init=primitive] s2" in result.output, result.output
    assert "primitive push/p1 s2" in result.output
    assert max(len(line) for line in result.output.splitlines()) <= 80


def test_status_names_the_code_of_each_job_where_grids_of_two_versions_share_a_folder(
        tmp_path) -> None:
    """A plan names the code its grid trains with; where a folder holds grids of two code
    versions, status gives each job's commit (its record's once it started) and counts them."""
    from dmfbench.experiments.grid import GridSpec, plan
    from dmfbench.experiments.provenance import code_version
    from dmfbench.experiments.status import status_rows, write_plan
    from tests.conftest import TINY

    ours = tmp_path / "ours"
    write_plan(plan(GridSpec(methods=["ddpg-her"], tasks=["push"], envs=["env-1"], seeds=[0],
                             profile="smoke", overrides=TINY), ours), ours)
    assert {r["code_version"] for r in status_rows(ours)} == {code_version()}
    one = runner.invoke(app, ["status", "-r", str(ours)], terminal_width=80).output
    (header,) = [line for line in one.splitlines() if line.startswith("state")]
    assert "code" not in header and f"code: {code_version()} (" in one, one  # one version

    def entry(name, code=None):
        return {"kind": "run", "folder": name, "task": "push", "env": "env-1",
                "method": "ddpg-her", "seed": 0, "total_env_steps": 100000,
                **({"code": code} if code else {})}

    (tmp_path / "grid.json").write_text(json.dumps({"jobs": [
        entry("a", "0.1.0+gaaaaaaa"), entry("b", "0.1.0+gbbbbbbb"), entry("c", "0.1.0+gbbbbbbb"),
        entry("d"), entry("e", "\x1b[2J[red]x")]}))
    (tmp_path / "c").mkdir()  # begun by other code than its plan names: the record decides
    (tmp_path / "c" / "config.json").write_text(json.dumps(
        {"status": "running", "code_version": "0.1.0+gccccccc"}))
    (tmp_path / "c" / "state.json").write_text("{}")
    result = runner.invoke(app, ["status", "-r", str(tmp_path)], terminal_width=80)
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    (header,) = [line for line in lines if line.startswith("state")]
    assert header.split()[-1] == "code"
    assert [line.split()[::len(line.split()) - 1] for line in lines
            if line.startswith(("missing", "interr"))] == [
        ["missing", "aaaaaaa"], ["missing", "bbbbbbb"], ["interrupted", "ccccccc"],
        ["missing", "0/100k"], ["missing", "?"]], result.output  # d names no code, e no version
    assert ("code: 0.1.0+gaaaaaaa (1 job), 0.1.0+gbbbbbbb (1 job), 0.1.0+gccccccc (1 job), "
            "? (1 job); 1 planned before plans named their code" in result.output), result.output
    assert "\x1b" not in result.output
    assert max(len(line) for line in lines if not line.startswith("code:")) <= 80


def _commands(group, path=()):
    # typer's groups and commands (typer >= 0.29 carries its own click: no click import here)
    for name, command in group.commands.items():
        if hasattr(command, "commands"):
            yield from _commands(command, (*path, name))
        else:
            yield (*path, name), command


def test_every_option_has_help_and_choices_are_listed() -> None:
    """--help documents every option, lists the choices of enumerated ones (tasks and profiles
    from their registries), and prints flags and bracketed text as written."""
    import typer.main

    from dmfbench.envs import TASK_SPECS
    from dmfbench.rl.config import PROFILE_NAMES

    group = typer.main.get_command(app)
    missing = [f"{' '.join(path)} {param.opts[0]}" for path, command in _commands(group)
               for param in command.params
               if param.param_type_name == "option" and not param.help
               and param.opts[0] not in ("--help",)]
    assert not missing, missing
    text = runner.invoke(app, ["grid", "--help"], terminal_width=200).output
    assert f"[{'|'.join(PROFILE_NAMES)}|FILE.toml]" in text and "[local|ray]" in text
    assert f"of {', '.join(TASK_SPECS)} (default: the paper's, push,slide)" in text
    assert "--dry-run  " in text or "--dry-run\n" in text or "--dry-run " in text
    assert "<bool>" not in text
    run_help = runner.invoke(app, ["run", "--help"], terminal_width=200).output
    assert f"[{'|'.join(TASK_SPECS)}]" in run_help and "[[variant]]" in run_help


def test_ctrl_c_says_how_to_continue(capsys) -> None:
    """Ctrl-C (KeyboardInterrupt) ends a command with 130 and one line saying what is kept."""
    import pytest
    import typer

    from dmfbench.cli.options import user_errors

    @user_errors
    def interrupted() -> None:
        raise KeyboardInterrupt

    with pytest.raises(typer.Exit) as stop:
        interrupted()
    assert stop.value.exit_code == 130
    assert "the same command continues" in capsys.readouterr().err


def test_status_without_a_plan_reads_each_record(tmp_path) -> None:
    """Run folders made by ``run`` (no grid plan): status names task, env, seed and budget."""
    from tests.conftest import TINY

    args = ["run", "--method", "ddpg-her", "--env", "env-3", "--out", str(tmp_path)]
    for item in TINY:
        args += ["--set", item]
    assert CliRunner().invoke(app, args).exit_code == 0
    result = CliRunner().invoke(app, ["status", "--results", str(tmp_path), "--json"])
    status = json.loads(result.output)
    (row,) = status["jobs"]
    assert (row["task"], row["env"], row["seed"], row["state"]) == ("push", "env-3", 0, "done")
    assert row["env_steps"] == row["total_env_steps"] > 0
    # The lines under the table, as data: counts, progress and (nothing left) no cost.
    summary = status["summary"]
    assert summary["states"] == {"done": 1}
    assert summary["env_steps_done"] == summary["env_steps_total"] == row["total_env_steps"]
    assert summary["core_hours_left"] is None and summary["hours_at_running_rate"] is None


def test_a_closed_pipe_ends_quietly() -> None:
    """``dmfbench envs list --json | head -0``: the reader is gone before the output comes; the
    command ends with 128 + SIGPIPE and no error text, as Unix tools do."""
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-m", "dmfbench.cli", "envs", "list", "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # long before the child has imported anything
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141 and err == ""


def test_each_option_name_means_one_thing_in_every_command() -> None:
    """-o/--out is where output goes and -r/--results the results folder a command reads, in
    every command; the episode seed is --episode-seed wherever an episode is seeded."""
    import typer.main

    for path, command in _commands(typer.main.get_command(app)):
        for param in command.params:
            if param.param_type_name != "option" or getattr(param, "hidden", False):
                continue
            opts = set(param.opts)
            if "-o" in opts:
                assert "--out" in opts, (path, param.opts)
            if "-r" in opts:
                assert opts == {"-r", "--results"}, (path, param.opts)
            assert "--seed" not in opts or path == ("run",), (path, param.opts)
            assert "--report-dir" not in opts and "--to" not in opts, (path, param.opts)


def test_old_spellings_work_for_one_release_with_a_warning(tmp_path) -> None:
    """``status -o X`` (the results folder read) still reads X and says what to type now;
    ``report -o`` naming a folder of runs (its old meaning) is refused, not written into."""
    (tmp_path / "push_env-1_x").mkdir()
    (tmp_path / "push_env-1_x" / "config.json").write_text("{}")
    old = runner.invoke(app, ["status", "-o", str(tmp_path)])
    assert old.exit_code == 0 and "-o/--out is deprecated here; use -r/--results" in old.output
    new = runner.invoke(app, ["status", "-r", str(tmp_path)])
    assert new.exit_code == 0 and "deprecated" not in new.output
    report = runner.invoke(app, ["report", "-o", str(tmp_path), "-r", str(tmp_path / "none")])
    assert report.exit_code == 2
    report = runner.invoke(app, ["report", "-r", str(tmp_path), "-o", str(tmp_path)])
    assert report.exit_code == 2 and "holds runs, not a report" in report.output, report.output


def test_the_logged_eta_of_a_resumed_grid_counts_only_steps_trained_since_it_began(
        monkeypatch) -> None:
    """A resumed run reports its snapshot's steps at once; counting them as trained in the first
    minute promised an ETA of minutes for an hour's work."""
    import io
    import itertools

    from rich.console import Console

    from dmfbench.cli import runs

    clock = itertools.count(0.0, 100.0)  # every call to the clock is 100 s later
    monkeypatch.setattr("time.monotonic", lambda: next(clock))
    out = io.StringIO()
    monkeypatch.setattr(runs, "err_console", Console(file=out, force_terminal=False))
    hook = runs._progress_log(1, lambda: 0)
    hook(250_000, 500_000)  # the snapshot's steps, reported at the start
    hook(260_000, 500_000)  # 10,000 trained in 100 s: 240,000 left take 2,400 s
    assert "ETA 0:40:00" in out.getvalue(), out.getvalue()


def test_reading_results_does_not_import_torch() -> None:
    """``status``, ``report``, ``compare`` and ``export`` read JSON and CSV: importing what they
    need must not import torch or SB3 (seconds of every call, for tensors they never touch)."""
    import subprocess
    import sys

    probe = ("import sys, dmfbench.cli, dmfbench.analysis.report, dmfbench.analysis.comparisons, "
             "dmfbench.analysis.results, dmfbench.experiments.status; "
             "print(sorted(m for m in ('torch', 'stable_baselines3') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"


def test_status_by_cell_gives_a_mark_a_seed_in_each_arms_row(tmp_path) -> None:
    """``status --cells``: a row per arm, a column per target, one mark a seed in seed order (a
    space where the arm has no job at that seed), the primitives under the table; a finished
    run is ``x``, one planned but not started ``?``."""
    from dmfbench.experiments.status import by_cell

    def job(kind, env, label, seed):
        return {"kind": kind, "folder": str(tmp_path / f"{env}-{label}-{seed}"), "task": "push",
                "env": env, "method": label.split(" ")[0], "label": label, "seed": seed,
                "total_env_steps": 10}

    jobs = [job("primitive", "p1", "ddpg-her", 0), job("run", "env-1", "ddpg-her", 0),
            job("run", "env-1", "ddpg-her", 2), job("run", "env-2", "dmf3 [x=1]", 1)]
    (tmp_path / "grid.json").write_text(json.dumps({"jobs": jobs}))
    view = by_cell([{**j, "state": s} for j, s in zip(jobs, ["done", "done", "failed",
                                                               "running"])])
    assert view.seeds == [0, 1, 2] and view.cells == ["push/env-1", "push/env-2"]
    assert view.arms == {"ddpg-her": {"push/env-1": "x !"}, "dmf3 [x=1]": {"push/env-2": " > "}}
    assert view.primitives == {"push/p1": "x  "}
    result = runner.invoke(app, ["status", "-r", str(tmp_path), "--cells"], terminal_width=100)
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    assert any(line.split() == ["ddpg-her", "?", "?"] for line in lines), result.output
    assert any(line.startswith("dmf3 [x=1]") for line in lines)  # the label as written
    assert "primitives: push/p1 ?" in result.output and "4 missing" in result.output
