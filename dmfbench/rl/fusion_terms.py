"""Eq. 2's terms by name: the fused features h_f concatenate the kept terms, in this order.

Each term maps the branch outputs h_1..h_n (each (batch, d)) to one (batch, d) block. The
table is the one place a fusion operator is defined: ``FusionLayer`` computes from it and config
validation (``dmf_terms``) reads its names. The functions receive the torch module, so that
this table loads without torch and the command line starts without it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

# (torch, branch outputs, the fusion's FC layer) -> one (batch, d) block.
Term = Callable[[Any, Sequence[Any], Any], Any]

TERMS: dict[str, Term] = {
    "sum": lambda torch, h, fc: torch.stack(h).sum(0),
    "product": lambda torch, h, fc: torch.stack(h).prod(0),
    "fc": lambda torch, h, fc: fc(torch.cat(list(h), dim=-1)),
    # Not in the paper: the strongest branch per feature, as max-pooling fuses several sources;
    # like the sum, a primitive's own features pass through it unchanged when it dominates.
    "max": lambda torch, h, fc: torch.stack(h).amax(0),
}
# The paper's Eq. 2 keeps every one of its terms.
PAPER_TERMS = ("sum", "product", "fc")


def check_terms(terms: Sequence[str]) -> tuple[str, ...]:
    """``terms`` in the table's order; a one-line error unless a non-empty subset of it."""
    if not terms or any(t not in TERMS for t in terms) or len(set(terms)) != len(terms):
        raise ValueError(f"dmf_terms={','.join(terms)}: a subset of {', '.join(TERMS)}")
    return tuple(t for t in TERMS if t in terms)
