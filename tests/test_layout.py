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


def _local_imports() -> dict[str, set[str]]:
    """module -> the names it imports inside functions (``a.b`` for ``from a.b import c``)."""
    import ast

    found: dict[str, set[str]] = {}
    for path in sorted((ROOT / "dmfbench").rglob("*.py")):
        module = ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for inner in ast.walk(node):
                    if isinstance(inner, ast.ImportFrom) and inner.module:
                        found.setdefault(module, set()).add(inner.module)
                    elif isinstance(inner, ast.Import):
                        found.setdefault(module, set()).update(a.name for a in inner.names)
    return found


def test_function_local_imports_are_the_listed_ones() -> None:
    """Imports inside functions hide import circles; each one left is listed with its reason in
    pyproject.toml ([tool.dmfbench.local-imports]), and each listing is still used."""
    import tomllib

    listed = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["dmfbench"][
        "local-imports"]
    used: set[tuple[str, str]] = set()
    for module, names in _local_imports().items():
        owner = max((m for m in listed if module == m or module.startswith(m + ".")),
                    key=len, default=None)
        assert owner is not None, f"{module} imports {sorted(names)} inside functions: unlisted"
        allowed = listed[owner]["imports"]
        for name in names:
            match = next((a for a in allowed if a == "*" or name == a or
                          name.startswith(a + ".")), None)
            assert match is not None, f"{module} imports {name} inside a function: unlisted"
            used.add((owner, match))
    unused = {(m, a) for m, entry in listed.items() for a in entry["imports"]} - used
    assert not unused, f"listed but not imported inside a function any more: {sorted(unused)}"
