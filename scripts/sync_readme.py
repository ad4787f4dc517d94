"""Copy the report files the README and docs quote into them: every block between
``<!-- begin: PATH -->`` and ``<!-- end: PATH -->`` becomes the text of PATH (relative to the
repository root). ``tests/test_readme.py`` fails while a block differs from its file, so the
measured tables cannot go stale; run this after ``dmfbench report``.

    python scripts/sync_readme.py          # rewrite README.md and docs/*.md in place
    python scripts/sync_readme.py --check  # exit 1 naming each stale block
    python scripts/sync_readme.py --check --readme OTHER.md
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BLOCK = re.compile(r"(<!-- begin: (?P<path>[^ ]+) -->\n)(?P<body>.*?)(<!-- end: (?P=path) -->)",
                   flags=re.S)


def quoted_blocks(text: str) -> list[tuple[str, str]]:
    """(path, the README's copy) for each quoted block."""
    return [(m["path"], m["body"]) for m in BLOCK.finditer(text)]


def synced(text: str) -> str:
    """``text`` with each block replaced by its file's current text."""
    def fill(m: re.Match[str]) -> str:
        source = (ROOT / m["path"]).read_text()
        return m.group(1) + source + ("" if source.endswith("\n") else "\n") + m.group(4)

    return BLOCK.sub(fill, text)


def main(argv: list[str]) -> int:
    files = ([Path(argv[argv.index("--readme") + 1])] if "--readme" in argv else
             [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))])
    stale_files = 0
    for readme in files:
        text = readme.read_text()
        new = synced(text)
        if "--check" in argv:
            stale = [path for (path, body), (_, fresh) in
                     zip(quoted_blocks(text), quoted_blocks(new)) if body != fresh]
            for path in stale:
                print(f"{readme.name}: the block quoting {path} differs from the file; run "
                      "python scripts/sync_readme.py", file=sys.stderr)
            stale_files += bool(stale)
        elif new != text:
            readme.write_text(new)
    return 1 if stale_files else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
