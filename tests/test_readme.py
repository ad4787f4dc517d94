"""Every `dmfbench` command in the README's code blocks runs as written, on tiny budgets: a
command the README shows and the CLI rejects is a bug in one of them.

Budgets are shrunk (the `smoke` profile and tiny `--set` values instead of `quick`; `--dry-run`
for grids of many runs), paths point into a temporary folder, and the demo (minutes) and the
MuJoCo viewer (a window) are left to a person; everything else is the README's own line.
"""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import TINY
from .test_render import HAVE_GL

README = Path(__file__).parent.parent / "README.md"
# Where the commands and results the README points to now live.
USAGE = README.parent / "docs" / "USAGE.md"
RESULTS = README.parent / "docs" / "RESULTS.md"
DOCS = (README, USAGE, RESULTS)
# Commands a test cannot run as they are: minutes of training or a GUI window.
LEFT_TO_A_PERSON = ("dmfbench demo",)
# Grids of many runs: their plan is checked, not trained.
PLANNED_ONLY = ("dmfbench grid", "dmfbench reproduce")


def readme_commands() -> list[str]:
    """The `dmfbench ...` commands of the bash blocks of the README and of the docs it sends a
    user to (usage, results), comments dropped."""
    blocks = [b for doc in DOCS for b in re.findall(r"```bash\n(.*?)```", doc.read_text(),
                                                   flags=re.S)]
    commands = []
    for block in blocks:
        for line in block.splitlines():
            for part in line.split("&&"):
                part = part.split("  #")[0].strip()
                if part.startswith("dmfbench ") and not part.startswith(LEFT_TO_A_PERSON):
                    commands.append(part)
    return list(dict.fromkeys(commands))


def test_the_readme_shows_the_main_commands() -> None:
    shown = " ".join(readme_commands())
    for command in ("run", "grid", "report", "status", "reproduce", "export", "envs list",
                    "primitives train", "render", "methods list", "compare"):
        assert f"dmfbench {command}" in shown, command


@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("readme")


def _as_test(command: str, workspace: Path) -> list[str]:
    args = shlex.split(command)[1:]
    results = str(workspace / "results")
    reads_shipped = args[0] in ("report", "compare") and any(a.startswith("results/")
                                                            for a in args)
    out: list[str] = []
    for i, arg in enumerate(args):
        before = args[i - 1] if i > 0 else ""
        if before in ("--profile", "-p") and arg == "quick" and not reads_shipped:
            arg = "smoke"  # a tiny budget for what trains; shipped records keep their profile
        if before in ("--profile", "-p") and arg.endswith(".toml"):
            # The docs copy a shipped profile and edit it first (the line above the command):
            # so does the test, giving the copy the file's name.
            path = workspace / arg
            path.write_text((README.parent / "dmfbench" / "profiles" / "quick.toml").read_text()
                            .replace('name = "quick"', f'name = "{path.stem}"')
                            .replace("epoch_steps = 500", "epoch_steps = 2000"))
            arg = str(path)
        if arg == "results" and before in ("-o", "--out", "-r", "--results"):
            arg = results
        elif arg.startswith("results/") and (args[0] == "compare" or (
                args[0] == "report" and before in ("-r", "--results"))):
            arg = str(README.parent / arg)  # read-only: the shipped records themselves ...
        elif arg.startswith("results/") and before in ("-o", "--out"):
            arg = str(workspace / arg)  # ... and what is written from them goes elsewhere
        if before in ("-o", "--out") and arg.endswith((".png", ".gif")):
            arg = str(workspace / arg)
        out.append(arg)
    if "<run-folder>" in command:
        folder = next(p for p in (workspace / "results").iterdir() if p.name.startswith("push_"))
        out = [str(folder) if a == "results/<run-folder>" else a for a in out]
    trains = out[0] in ("run", "grid", "reproduce") or out[:2] == ["primitives", "train"]
    if trains:
        out += [x for item in TINY for x in ("--set", item)]
    if command.startswith(PLANNED_ONLY):
        out.append("--dry-run")
    if out[:2] == ["primitives", "train"] and "--seeds" in out:
        out[out.index("--seeds") + 1] = "1"  # one seed's three primitives: nine cost a minute more
    if out[:2] == ["primitives", "zero-shot"]:
        out += ["-n", "2"]  # two episodes a cell, not a hundred
    given = any(a in ("-o", "--out", "-r", "--results") for a in out)
    if trains and not given:
        out += ["-o", results]
    elif out[0] in ("status", "report", "primitives", "export") and not given:
        out += ["-r", results]
    return out


@pytest.mark.slow
def test_every_readme_command_runs(workspace: Path) -> None:
    """Each as its own process, as a user types it; training first, so that status, report,
    export and render find runs whatever the README's order."""
    import shutil

    shutil.copytree(README.parent / "envs_xml", workspace / "envs_xml",
                    ignore=shutil.ignore_patterns("fetch_assets"))
    ran = []
    commands = readme_commands()
    commands.sort(key=lambda c: not c.startswith(("dmfbench run", "dmfbench primitives train")))
    for command in commands:
        args = _as_test(command, workspace)
        if (args[0] == "render" or args[:2] == ["envs", "render"]) and not HAVE_GL:
            continue  # no OpenGL backend here (test_render says the same)
        result = subprocess.run([sys.executable, "-m", "dmfbench.cli", *args], cwd=workspace,
                                capture_output=True, text=True, timeout=600)
        assert result.returncode == 0, (f"{command}\n-> dmfbench {' '.join(args)}\n"
                                        f"{result.stdout[-2000:]}{result.stderr[-2000:]}")
        ran.append(command)
    assert len(ran) >= 15, ran


def _answer_tables() -> list[list[str]]:
    """The Markdown tables of the README's answer section, each a list of its lines; those quoted
    from report files (checked whole, below) left out."""
    section = RESULTS.read_text().split("## The answer so far", 1)[1].split("\n## ", 1)[0]
    section = re.sub(r"<!-- begin: (\S+) -->\n.*?<!-- end: \1 -->", "", section, flags=re.S)
    tables: list[list[str]] = [[]]
    for line in section.splitlines():
        if line.startswith("|"):
            tables[-1].append(line)
        elif tables[-1]:
            tables.append([])
    return [t for t in tables if t]


def test_the_readmes_figures_are_the_shipped_records() -> None:
    """Every per-seed success the README's screen table shows (headed "arm") is what the shipped
    records in `results/ablations/` say (seeds in order, checkpoints in column order), so the
    README cannot round a number its own way; Table I's cells are quoted from the report, below."""
    from dmfbench.analysis.results import load_results

    tables = _answer_tables()
    heads = [t[0].strip("|").split("|")[0].strip() for t in tables]
    assert "arm" in heads, heads
    for head, lines in zip(heads, tables):
        folder = "ablations" if head == "arm" else "quick"
        frame = load_results(README.parent / "results" / folder).frame
        if head != "arm":
            task, env = head.split()
            frame = frame[(frame.task == task) & (frame.env == env)]
        labels = sorted(int(c) for c in frame.label.unique())
        rows = [line for line in lines if line.startswith("| `")]
        assert rows, f"the answer's table headed {head!r} has no arms"
        for line in rows:
            cells = [c.strip().strip("*") for c in line.strip("|").split("|")]
            arm = re.match(r"`([^`]+)`", cells[0]).group(1)  # type: ignore[union-attr]
            runs = frame[frame.method == arm].sort_values("seed")
            assert not runs.empty, f"README arm {arm!r} has no shipped records in {folder}"
            assert len(cells) == 1 + len(labels), f"{arm}: one column per checkpoint {labels}"
            for label, shown in zip(labels, cells[1:]):
                measured = " / ".join(f"{v:.2f}" for v in runs[runs.label == label].success_rate)
                assert shown.replace("*", "") == measured, (arm, label)


def test_the_readmes_quoted_report_files_are_current() -> None:
    """The README's measured Table I is `results/report/quick/table_beside_paper.md` quoted
    verbatim (between `<!-- begin: PATH -->` and `<!-- end: PATH -->`); a block that differs from
    its file, which the shipped-results test regenerates from the records, fails here."""
    text = RESULTS.read_text()
    for name in ("table_beside_paper.md", "table_per_seed.md"):
        assert f"<!-- begin: results/report/quick/{name} -->" in text, name
    assert "<!-- begin: results/report/quick/table_first_last.md -->" in README.read_text()
    script = str(README.parent / "scripts" / "sync_readme.py")
    check = subprocess.run([sys.executable, script, "--check"], capture_output=True, text=True)
    assert check.returncode == 0, check.stderr


def test_a_stale_quoted_block_is_named(tmp_path: Path) -> None:
    stale = tmp_path / "README.md"
    begin = "<!-- begin: results/report/quick/table_beside_paper.md -->\n"
    stale.write_text(RESULTS.read_text().replace(begin, begin + "| a row the report lacks |\n"))
    check = subprocess.run([sys.executable, str(README.parent / "scripts" / "sync_readme.py"),
                            "--check", "--readme", str(stale)], capture_output=True, text=True)
    assert check.returncode == 1
    assert "results/report/quick/table_beside_paper.md differs" in check.stderr
