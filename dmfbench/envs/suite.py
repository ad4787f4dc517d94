"""The built-in environment suite: primitives (sources for DMF) and the paper's targets env-1..env-3.

Primitives keep the stock object and differ only in transition dynamics (surface friction, object
mass, joint damping), as the paper's M_p1..M_pn. Targets change the object's shape (Fig. 4: bread,
lemon, cereal box), the surface, and add fixed obstacles. Sizes are real-world proportions scaled so
the Fetch gripper can push or slide them (a loaf 25x12x10 cm, a lemon 7x5x5 cm, a cereal box
30x20x7 cm, each scaled to a few centimetres).

The cereal box lies on its back (10 x 7 x 2.5 cm). Stood upright (2.5 cm deep, 10 cm tall) it tipped
over under the gripper's hand in 19 of 20 scripted pushes, so the goal, at the upright centre's
height, asked a different and harder task of env-3 than of the other cells (a lying box must come
within 3.3 cm in xy instead of 5). Lying down it never tipped (``tests/test_physics.py``).

Frictions: ``surface.friction`` is what the object-table contact uses (an explicit MuJoCo
contact pair); ``object.friction`` applies to the object's contacts with the gripper and obstacles.
"""

from __future__ import annotations

import dataclasses

from dmfbench.envs.spec import ObjectSpec, ObstacleSpec, SurfaceSpec, VariantSpec

BREAD_RGBA = (0.82, 0.6, 0.3, 1.0)
LEMON_RGBA = (0.95, 0.85, 0.15, 1.0)
CEREAL_RGBA = (0.85, 0.15, 0.2, 1.0)
BLOCK_RGBA = (0.2, 0.35, 0.8, 1.0)

# Push: the stock FetchPush block is a 5 cm cube of 2 kg on a wooden table (friction 1).
PUSH_BLOCK = ObjectSpec(shape="box", size=(0.025, 0.025, 0.025), mass=2.0, friction=1.0,
                        rgba=BLOCK_RGBA)
# Slide: the stock FetchSlide puck is a cylinder (r 2.5 cm) of 2 kg; table and puck friction 0.1.
SLIDE_PUCK = ObjectSpec(shape="cylinder", size=(0.025, 0.02), mass=2.0, friction=0.1,
                        rgba=BLOCK_RGBA)

# The shift targets' 2.4 cm cube (half-extent 1.2 cm), on ice of a given friction.
TINY_CUBE = ObjectSpec("box", (0.012, 0.012, 0.012), mass=0.5, friction=0.5, rgba=BLOCK_RGBA)
ICE_RGBA = (0.85, 0.92, 1.0, 1.0)

WOOD = SurfaceSpec(name="wood", friction=1.0, rgba=(0.6, 0.45, 0.3, 1.0))
POLISHED = SurfaceSpec(name="polished-wood", friction=0.1, rgba=(0.55, 0.4, 0.28, 1.0))


def _push_variants() -> list[VariantSpec]:
    return [
        VariantSpec("p1", "push", "primitive", "stock FetchPush: 2 kg block on wood (friction 1.0)",
                    PUSH_BLOCK, WOOD),
        VariantSpec("p2", "push", "primitive", "slippery: laminate (friction 0.5), 1 kg block",
                    ObjectSpec("box", PUSH_BLOCK.size, mass=1.0, friction=0.5, rgba=BLOCK_RGBA),
                    SurfaceSpec("laminate", 0.5, (0.85, 0.85, 0.8, 1.0))),
        VariantSpec("p3", "push", "primitive",
                    "grippy: rubber mat (friction 1.5), 4 kg block, damped joint (0.5)",
                    ObjectSpec("box", PUSH_BLOCK.size, mass=4.0, friction=1.5, damping=0.5,
                               rgba=BLOCK_RGBA),
                    SurfaceSpec("rubber-mat", 1.5, (0.25, 0.25, 0.25, 1.0))),
        VariantSpec("env-1", "push", "target", "a loaf of bread on a linen tablecloth",
                    ObjectSpec("bread", (0.04, 0.022, 0.02), mass=1.0, friction=0.8,
                               rgba=BREAD_RGBA),
                    SurfaceSpec("linen", 0.8, (0.9, 0.88, 0.8, 1.0))),
        VariantSpec("env-2", "push", "target", "a lemon on a ceramic counter, one obstacle",
                    ObjectSpec("lemon", (0.035, 0.025, 0.025), mass=0.5, friction=0.9,
                               rgba=LEMON_RGBA),
                    SurfaceSpec("ceramic", 0.6, (0.75, 0.8, 0.85, 1.0)),
                    (ObstacleSpec(xy=(0.12, 0.12), shape="cylinder", size=(0.02, 0.04)),)),
        VariantSpec("env-3", "push", "target", "a cereal box (lying) on steel, two obstacles",
                    ObjectSpec("cereal_box", (0.05, 0.035, 0.0125), mass=0.8, friction=0.7,
                               rgba=CEREAL_RGBA),
                    SurfaceSpec("steel", 0.4, (0.6, 0.62, 0.65, 1.0)),
                    (ObstacleSpec(xy=(0.12, -0.12), shape="box", size=(0.02, 0.02, 0.04)),
                     ObstacleSpec(xy=(-0.12, 0.12), shape="box", size=(0.02, 0.02, 0.04)))),
    ]


def _push_shift_variants() -> list[VariantSpec]:
    """Push's second target set, where transfer has something to do (env-1..3 barely change the
    task for p1, which solves them zero-shot at 0.64-0.86). Chosen by measuring the shipped push
    primitives' zero-shot success on candidates (docs/USAGE.md, "Shift targets"): in
    ``shift-ice`` and ``shift-stock`` (p1's own block: only the surface changed) p1 fails
    (<= 0.3 on every seed) while p2, trained on a slipperier surface, does not (kind a: DMF's
    premise, knowledge from several environments); ``shift-light`` was chosen as kind (a) too,
    but one seed's p2 is below 0.5 on it; in ``shift-lemon``, ``shift-heavy`` (the lemon at
    twice the mass), ``shift-cube`` and ``shift-tiny`` (the same cube on a slipperier ice) every
    primitive fails (kind b). Scratch learns ``shift-cube`` within 200k env steps on seed 3 on
    one CPU but not another, ``shift-tiny`` not on seed 0 (docs/USAGE.md)."""
    return [
        VariantSpec("shift-ice", "push", "target",
                    "shift (p1 fails, p2 does not): a 1 kg block on ice (friction 0.2)",
                    ObjectSpec("box", PUSH_BLOCK.size, mass=1.0, friction=0.5, rgba=BLOCK_RGBA),
                    SurfaceSpec("ice", 0.2, ICE_RGBA)),
        VariantSpec("shift-stock", "push", "target",
                    "shift (p1 fails, p2 does not): p1's own 2 kg block on ice (friction 0.2)",
                    PUSH_BLOCK, SurfaceSpec("ice", 0.2, ICE_RGBA)),
        VariantSpec("shift-light", "push", "target",
                    "shift (p1 fails, p2 does not): a 0.3 kg block on waxed laminate (friction "
                    "0.25)",
                    ObjectSpec("box", PUSH_BLOCK.size, mass=0.3, friction=0.3, rgba=BLOCK_RGBA),
                    SurfaceSpec("waxed-laminate", 0.25, (0.85, 0.85, 0.8, 1.0))),
        VariantSpec("shift-lemon", "push", "target",
                    "shift (every primitive fails): a lemon on ice (friction 0.15)",
                    ObjectSpec("lemon", (0.035, 0.025, 0.025), mass=0.5, friction=0.5,
                               rgba=LEMON_RGBA),
                    SurfaceSpec("ice", 0.15, ICE_RGBA)),
        VariantSpec("shift-heavy", "push", "target",
                    "shift (every primitive fails): a 1 kg lemon on ice (friction 0.15)",
                    ObjectSpec("lemon", (0.035, 0.025, 0.025), mass=1.0, friction=0.5,
                               rgba=LEMON_RGBA),
                    SurfaceSpec("ice", 0.15, ICE_RGBA)),
        VariantSpec("shift-cube", "push", "target",
                    "shift (every primitive fails): a 2.4 cm, 0.5 kg cube on ice (friction 0.15)",
                    TINY_CUBE, SurfaceSpec("ice", 0.15, ICE_RGBA)),
        VariantSpec("shift-tiny", "push", "target",
                    "shift (every primitive fails): a 2.4 cm, 0.5 kg cube on ice (friction 0.1)",
                    TINY_CUBE, SurfaceSpec("ice", 0.1, ICE_RGBA)),
    ]


def _slide_variants() -> list[VariantSpec]:
    return [
        VariantSpec("p1", "slide", "primitive",
                    "stock FetchSlide: 2 kg puck on polished wood (friction 0.1)",
                    SLIDE_PUCK, POLISHED),
        VariantSpec("p2", "slide", "primitive", "icy: friction 0.05, 1 kg puck",
                    ObjectSpec("cylinder", SLIDE_PUCK.size, mass=1.0, friction=0.05,
                               rgba=BLOCK_RGBA),
                    SurfaceSpec("ice", 0.05, (0.8, 0.9, 1.0, 1.0))),
        VariantSpec("p3", "slide", "primitive",
                    "sticky: friction 0.2, 3 kg puck, damped joint (0.1)",
                    ObjectSpec("cylinder", SLIDE_PUCK.size, mass=3.0, friction=0.2, damping=0.1,
                               rgba=BLOCK_RGBA),
                    SurfaceSpec("varnish", 0.2, (0.5, 0.35, 0.2, 1.0))),
        VariantSpec("env-1", "slide", "target", "a loaf of bread on a waxed table",
                    ObjectSpec("bread", (0.04, 0.022, 0.02), mass=1.0, friction=0.1,
                               rgba=BREAD_RGBA),
                    SurfaceSpec("waxed-wood", 0.08, (0.7, 0.5, 0.3, 1.0))),
        VariantSpec("env-2", "slide", "target", "a lemon on glass, one obstacle",
                    ObjectSpec("lemon", (0.035, 0.025, 0.025), mass=0.5, friction=0.12,
                               rgba=LEMON_RGBA),
                    SurfaceSpec("glass", 0.12, (0.7, 0.85, 0.85, 1.0)),
                    (ObstacleSpec(xy=(0.45, 0.25), shape="cylinder", size=(0.02, 0.04)),)),
        VariantSpec("env-3", "slide", "target", "a cereal box (lying) on laminate, two obstacles",
                    ObjectSpec("cereal_box", (0.05, 0.035, 0.0125), mass=0.8, friction=0.1,
                               rgba=CEREAL_RGBA),
                    SurfaceSpec("laminate", 0.1, (0.85, 0.85, 0.8, 1.0)),
                    (ObstacleSpec(xy=(0.35, -0.25), shape="box", size=(0.02, 0.02, 0.04)),
                     ObstacleSpec(xy=(0.6, 0.2), shape="box", size=(0.02, 0.02, 0.04)))),
    ]


def _pick_variants() -> list[VariantSpec]:
    """Pick-and-place (not in the paper): push's primitives and targets, to be lifted. The
    targets' objects fit between the open fingers (10 cm): the bread across its 4.4 cm width,
    the lemon across 5 cm, the lying cereal box across 7 cm."""
    out = []
    for variant in _push_variants():
        description = variant.description.replace("stock FetchPush", "stock FetchPickAndPlace")
        out.append(dataclasses.replace(variant, task="pick", description=description))
    return out


def builtin_variants() -> list[VariantSpec]:
    """Every built-in variant, by task (push, slide, pick), each in the documented order
    (primitives p1, p2, p3 first, then the paper's targets, then push's shift targets)."""
    return _push_variants() + _push_shift_variants() + _slide_variants() + _pick_variants()
