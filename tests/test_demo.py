"""The demo trains its arms from shipped primitives and prints them side by side (here on
the smoke budget, with the session's primitive library standing in for the shipped one)."""

from __future__ import annotations

from pathlib import Path

import pytest

from dmfbench.demo import ARMS, run_demo, table

from .conftest import TINY


def test_demo_from_shipped_primitives(library: Path, tmp_path: Path) -> None:
    arms = run_demo(tmp_path / "demo", 2, source=library, profile="smoke",
                    overrides=[*TINY, "checkpoints=1,2"])
    assert [a.outcome for a in arms] == ["done"] * len(ARMS)
    text = table(arms)
    assert "dmf3-mgr [dmf_critic_init=primitive]" in text and "tl-mgr [tl_transfer=critic]" in text
    assert text.count("\n") == 2 + len(ARMS)
    # The primitives were copied, not retrained: the library's files, byte for byte.
    copied = sorted((tmp_path / "demo" / "primitives").glob("push/*/*/model.safetensors"))
    assert len(copied) == 3
    for path in copied:
        original = library / path.relative_to(tmp_path / "demo")
        assert path.read_bytes() == original.read_bytes()


def test_demo_without_shipped_primitives_says_how_to_get_them(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="dmfbench primitives train"):
        run_demo(tmp_path / "demo", 1, source=tmp_path / "nothing", profile="smoke",
                 overrides=[*TINY, "checkpoints=1,2"])
