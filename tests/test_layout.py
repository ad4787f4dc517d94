"""The house's layout: the import drawing in docs/IMPORTS.md is the code's, and its arrows only
point down the layers (``lint-imports`` checks the contract itself in the README's test line)."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ORDER = ("entry", "cli", "analysis", "experiments", "rl", "package", "envs", "safe_io")


def _script():
    spec = importlib.util.spec_from_file_location("import_graph", ROOT / "scripts" / "import_graph.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_import_drawing_is_up_to_date_and_points_down() -> None:
    script = _script()
    assert script.main(["--check"]) == 0, "run python scripts/import_graph.py"
    wings = script.drawing().split("## Modules")[0]
    arrows = re.findall(r"^  (\w+) --> (\w+)$", wings, flags=re.M)
    assert arrows and all(ORDER.index(a) < ORDER.index(b) for a, b in arrows), arrows
