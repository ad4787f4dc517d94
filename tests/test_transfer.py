"""The transfer matrix: each primitive's zero-shot success on every target, measured into the
results folder and reported from it."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from dmfbench.cli import app
from dmfbench.experiments.runs import execute
from dmfbench.experiments.spec import make_spec
from dmfbench.experiments.transfer import FOLDER, TABLE, matrix_markdown, read

from .conftest import TINY

runner = CliRunner()


@pytest.mark.slow
def test_zero_shot_matrix_is_measured_recorded_and_reported(library: Path,
                                                            tmp_path: Path) -> None:
    results = tmp_path / "results"
    shutil.copytree(library / "primitives", results / "primitives")
    result = runner.invoke(app, ["primitives", "zero-shot", "-r", str(results), "-n", "2",
                                 "--envs", "env-1,env-3"])
    assert result.exit_code == 0, result.output
    table = read(results)
    # Every complete primitive of the library (p1-p3 at seed 0, and whatever other tests of
    # this pytest run added), on each of the two targets.
    from dmfbench.experiments.rundir import RunFolder

    complete = [p.parent for p in (results / "primitives" / "push").glob("*/*/config.json")
                if RunFolder(p.parent).is_complete(need_model=True)]
    assert table is not None and len(table) == 2 * len(complete) >= 3 * 2
    assert set(table.primitive) == {"p1", "p2", "p3"} and set(table.env) == {"env-1", "env-3"}
    assert table.episodes.eq(2).all() and table.success_rate.between(0, 1).all()
    text = matrix_markdown(results)
    assert text is not None and "| p1 | 0" in text and "env-3" in text and "\n#" not in text
    # The same primitive on its target gives what `evaluate` gives it there.
    from dmfbench.experiments.evaluate import evaluate_run

    p1 = next(p for p in complete if p.parent.name == "p1")
    seed = RunFolder(p1).read_record()["seed"]
    mine = table[(table.primitive == "p1") & (table.env == "env-1") & (table.seed == seed)]
    assert mine.success_rate.iloc[0] == pytest.approx(evaluate_run(p1, "env-1", 2).success_rate)
    # A report of the folder writes the matrix from the records alone.
    execute(make_spec("ddpg-her", "push", "env-1", 0, "smoke", TINY), results,
            log=lambda _: None)
    report = runner.invoke(app, ["report", "-r", str(results), "-o", str(tmp_path / "report")])
    assert report.exit_code == 0, report.output
    assert (tmp_path / "report" / "transfer_matrix.md").read_text() == text
    # Measuring another target adds its column and keeps the earlier ones, each with its record.
    again = runner.invoke(app, ["primitives", "zero-shot", "-r", str(results), "-n", "2",
                                "--envs", "env-2"])
    assert again.exit_code == 0, again.output
    both = read(results)
    assert both is not None and set(both.env) == {"env-1", "env-2", "env-3"}
    kept = both[both.env != "env-2"].sort_values(["primitive", "seed", "env"])
    assert kept.reset_index(drop=True).equals(
        table.sort_values(["primitive", "seed", "env"]).reset_index(drop=True))
    merged = matrix_markdown(results)
    assert merged is not None and "env-1, env-3 measured" in merged and "env-2 measured" in merged
    # Each row names its primitive's library key: two primitives of one seed stay apart.
    assert set(both.key) == {p.name for p in complete}


@pytest.mark.slow
def test_the_matrix_holds_the_primitives_the_folders_runs_took(library: Path,
                                                                tmp_path: Path) -> None:
    """A library can hold two primitives of a variant and seed (one superseded by a recipe
    change); the matrix a folder's runs are judged against is of those they took."""
    from dmfbench.experiments.primitives import primitive_dir
    from dmfbench.experiments.transfer import read_used, used_primitives

    results = tmp_path / "results"
    spec = make_spec("tl", "push", "env-1", 0, "smoke", TINY)
    for variant in ("p1", "p2", "p3"):  # the fixture's seed-0 primitives, and only those
        folder = primitive_dir(library, "push", variant, "smoke", 0, spec.config)
        shutil.copytree(folder, results / folder.relative_to(library))
    p1 = primitive_dir(results, "push", "p1", "smoke", 0, spec.config)
    shutil.copytree(p1, p1.parent / "0123456789ab")  # a second p1 of the same seed
    assert runner.invoke(app, ["primitives", "zero-shot", "-r", str(results), "-n", "2",
                               "--envs", "env-1"]).exit_code == 0
    whole = read(results)
    assert whole is not None and set(whole.key) == {p1.name, "0123456789ab",
                                                    *(primitive_dir(results, "push", v, "smoke",
                                                                    0, spec.config).name
                                                      for v in ("p2", "p3"))}
    # No run yet: the whole library, and the seed's two p1 runs are counted, not hidden.
    first = read_used(results)
    assert first is not None and first.table.equals(whole) and first.left_out == 0
    assert "| p1 | 0 (2 runs) |" in (matrix_markdown(results) or "")
    execute(spec, results, log=lambda _: None)
    assert used_primitives(results) == {("push", "p1", p1.name)}
    mine = read_used(results)
    assert mine is not None and list(mine.table.key) == [p1.name] and mine.left_out == 3
    text = matrix_markdown(results) or ""
    assert "| p1 | 0 |" in text and "| p2 |" not in text and "3 rows" in text


def test_an_exported_folder_is_judged_against_the_shipped_librarys_matrix() -> None:
    """The shipped study folders keep only their runs' records (the primitives, and the matrix
    measured on them, are the shipped library's): their matrix is the library's rows of the
    primitives their runs took, one per primitive and seed."""
    from dmfbench.experiments.transfer import read_used, used_primitives

    root = Path(__file__).parents[1] / "results"
    for name in ("fusion-vs-tl", "fair-chance", "ablations"):
        mine = read_used(root / name)
        assert mine is not None and mine.source == root / "quick", name
        took = used_primitives(root / name)
        assert set(zip(mine.table.task, mine.table.primitive, mine.table.key)) == took, name
        assert not mine.table.duplicated(["task", "primitive", "seed", "env"]).any(), name
        assert "shipped primitive library" in (matrix_markdown(root / name) or ""), name


@pytest.mark.parametrize("content", ["task,primitive\n", "1.5", "<b>p1</b>", "../x"])
def test_a_zero_shot_table_that_is_not_one_is_refused(tmp_path: Path, content: str) -> None:
    folder = tmp_path / FOLDER
    folder.mkdir()
    row = "task,primitive,seed,env,episodes,success_rate,sparse_return,mgr_return\n"
    if content == "1.5":
        row += "push,p1,0,env-1,2,1.5,-1,-1\n"
    elif content.startswith("<"):
        row += f"push,{content},0,env-1,2,0.5,-1,-1\n"
    elif content == "../x":  # a key is 12 hex digits, never a path
        row = row.replace("seed,", "seed,key,") + "push,p1,0,../x,env-1,2,0.5,-1,-1\n"
    else:
        row = content
    (folder / TABLE).write_text(row)
    with pytest.raises(ValueError, match=r"zero_shot\.csv"):
        read(tmp_path)


# The shift targets that meet their kind's zero-shot bounds on every seed of the primitives the
# shipped runs took (docs/USAGE.md, "Shift targets"): (a) p1 at most 0.3 while another primitive
# is at least 0.5; (b) every primitive at most 0.3. `shift-light`, chosen as (a), is not here: one
# seed's p2 is below 0.5 on it.
KIND_A = ("shift-ice", "shift-stock")
KIND_B = ("shift-lemon", "shift-heavy", "shift-cube", "shift-tiny")
# The learnability bound: `ddpg-her-mgr` from scratch reaches 0.8 within BUDGET env steps. The
# pilot's folders hold one budget each (a longer one is read at BUDGET too); MISSED are the runs
# that do not reach it, as docs/USAGE.md states them, by folder, target and seed (a seed run on
# two CPUs has a run in each folder, and the two can disagree).
BUDGET = 200_000
PILOTS = ("shift-pilot", "shift-pilot-300k")
MISSED = {("shift-pilot", "shift-tiny", 0), ("shift-pilot", "shift-cube", 3)}
# The targets the studies take, two of each kind: each reaches the bound on seeds 0-4.
LEARNABLE = ("shift-ice", "shift-stock", "shift-lemon", "shift-heavy")


def test_the_shift_targets_meet_their_zero_shot_bounds_on_every_seed() -> None:
    from dmfbench.experiments.transfer import read_used

    used = read_used(Path(__file__).parents[1] / "results" / "quick")
    assert used is not None
    push = used.table[used.table.task == "push"]
    for env in KIND_A:
        cell = push[push.env == env]
        assert cell.seed.nunique() == 5, env
        assert cell[cell.primitive == "p1"].success_rate.max() <= 0.3, env
        lowest = cell[cell.primitive != "p1"].groupby("primitive").success_rate.min()
        assert lowest.max() >= 0.5, (env, lowest.to_dict())
    for env in KIND_B:
        cell = push[push.env == env]
        assert cell.seed.nunique() == 5 and cell.success_rate.max() <= 0.3, env


def test_the_shift_targets_learnability_is_what_the_docs_say() -> None:
    """Every shipped pilot run reaches 0.8 within the budget but those docs/USAGE.md names, and
    the targets the studies take reach it on every seed 0-4."""
    from dmfbench.analysis.results import load_results

    reached_seeds: dict[str, set[int]] = {}
    for folder in PILOTS:
        frame = load_results(Path(__file__).parents[1] / "results" / folder).frame
        reached = frame[(frame.env_steps <= BUDGET) & (frame.success_rate >= 0.8)]
        for env, seed in sorted(set(zip(frame.env, frame.seed))):
            hit = bool(((reached.env == env) & (reached.seed == seed)).any())
            assert hit == ((folder, env, seed) not in MISSED), (folder, env, seed)
            if hit:
                reached_seeds.setdefault(env, set()).add(int(seed))
    for env in LEARNABLE:
        assert reached_seeds.get(env, set()) >= set(range(5)), (env, reached_seeds.get(env))


def test_the_candidate_screen_uses_the_runs_primitives_and_drops_at_the_bound(
        tmp_path: Path) -> None:
    """scripts/screen_shift_candidates.py evaluates the primitives the shipped runs use, one per
    seed, and drops a candidate at the first primitive above the bound (here 0: any success)."""
    import csv
    import importlib.util

    from dmfbench.experiments.transfer import read_used

    root = Path(__file__).parents[1]
    spec = importlib.util.spec_from_file_location(
        "screen", root / "scripts" / "screen_shift_candidates.py")
    assert spec is not None and spec.loader is not None
    screen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(screen)
    (tmp_path / "c.toml").write_text(
        '[[variant]]\nname = "test-screen-wood"\ntask = "push"\nrole = "target"\n'
        'description = "p1 own block on wood"\n'
        'object = { shape = "box", size = [0.025, 0.025, 0.025], mass = 2.0 }\n'
        'surface = { name = "wood", friction = 1.0 }\n')
    out = tmp_path / "screen.csv"
    args = [str(tmp_path / "c.toml"), "-r", str(root / "results" / "quick"), "-o", str(out),
            "-n", "2", "--order", "p3,p1"]
    assert screen.main([*args, "--drop", "1"]) == 0  # success never exceeds 1: every row
    rows = list(csv.DictReader(out.open()))
    used = read_used(root / "results" / "quick")
    assert used is not None
    p3 = used.table[(used.table.task == "push") & (used.table.primitive == "p3")]
    assert [r["key"] for r in rows if r["primitive"] == "p3"] == \
        list(p3.sort_values("seed").drop_duplicates("seed").key)
    assert all(r["code_version"] and r["cpu"] for r in rows)
    assert screen.main([*args, "--drop", "0"]) == 0  # the first success above 0 stops it
    again = list(csv.DictReader(out.open()))[len(rows):]  # appended, under the one header
    assert float(again[-1]["success_rate"]) > 0 and len(again) < len(rows)
