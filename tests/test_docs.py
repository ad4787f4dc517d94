"""The README and docs speak to users: what the tool does and what was measured, dated and tied
to commits and CPUs, never to who worked when or on which machine's folders; and the README is
a front door (short, the quick start on its first screen)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).parent.parent
DOCS = [ROOT / "README.md", ROOT / "results" / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
# Work-period wording ("the sixth session"), machine-local absolute paths, issue item numbers.
FORBIDDEN = {
    "work-period wording": re.compile(r"\bsessions?\b", re.I),
    "a machine-local path": re.compile(r"(?<![\w.~/-])/(?:work|tmp|root|home|opt|mnt)/"),
    "an issue item number": re.compile(r"#\d+ items?\b|\bitems? \d+\b|\bissues? #\d+", re.I),
}


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_docs_carry_no_work_period_wording_paths_or_item_numbers(doc: Path) -> None:
    found = [f"{doc.name}:{n}: {what}: {line.strip()[:80]}"
             for n, line in enumerate(doc.read_text().splitlines(), 1)
             for what, pattern in FORBIDDEN.items() if pattern.search(line)]
    assert not found, "\n".join(found)


def test_the_forbidden_patterns_catch_what_they_name() -> None:
    assert FORBIDDEN["work-period wording"].search("in the sixth session's runs")
    assert FORBIDDEN["a machine-local path"].search("dmfbench grid -o /work/table")
    assert not FORBIDDEN["a machine-local path"].search("results/quick/primitives/")
    assert FORBIDDEN["an issue item number"].search("#17 item 6: the screen")
    assert FORBIDDEN["an issue item number"].search("| goal (issue #8) |")
    assert not FORBIDDEN["an issue item number"].search("(jax-ml/jax#1539)")  # upstream's


# A shipped file the docs name: `docs/...` in code spans, and every relative Markdown link.
# (Other paths in code spans are often what a command writes, e.g. `results/demo`.)
NAMED_FILE = re.compile(r"`(docs/[^`\s*{}<>]+)`")
LINK = re.compile(r"\]\((?!https?:)([^)#\s]+)[^)]*\)")


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_file_the_docs_point_at_is_there(doc: Path) -> None:
    text = doc.read_text()
    missing = [name for name in NAMED_FILE.findall(text) if not (ROOT / name).exists()]
    missing += [link for link in LINK.findall(text) if not (doc.parent / link).exists()]
    assert not missing, f"{doc.relative_to(ROOT)} points at files that are not there: {missing}"


def test_the_readme_is_a_front_door() -> None:
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) < 250
    first_screen = "\n".join(lines[:40])
    assert "## Quick start" in first_screen and "dmfbench demo" in first_screen
