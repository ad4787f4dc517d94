"""Variant specifications: plain dataclasses describing one environment variant, and their validation.

A variant is everything that distinguishes one MuJoCo scene from another inside a task: the object's
shape, size, mass and friction, the table surface, and fixed obstacles. Specs are immutable and
hashable, so they can key caches and be written to JSON verbatim.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from dmfbench.envs.tasks import TASK_SPECS

TASKS = tuple(TASK_SPECS)  # the task registry's names
ROLES = ("primitive", "target")

# Number of size parameters each shape takes, and what they mean (all in metres, half-extents).
SHAPES: dict[str, tuple[str, ...]] = {
    "box": ("half_x", "half_y", "half_z"),
    "cylinder": ("radius", "half_height"),
    "bread": ("half_length", "half_width", "half_height"),
    "lemon": ("semi_axis_x", "semi_axis_y", "semi_axis_z"),
    # Lying on its back: a box stood upright tips under the hand (see ``suite.py``).
    "cereal_box": ("half_length", "half_width", "half_height"),
}
OBSTACLE_SHAPES: dict[str, tuple[str, ...]] = {
    "box": ("half_x", "half_y", "half_z"),
    "cylinder": ("radius", "half_height"),
}


def footprint_radius(shape: str, size: tuple[float, ...]) -> float:
    """Radius of a circle containing a shape's footprint on the table, in any yaw."""
    if shape == "cylinder":
        return size[0]
    return math.hypot(size[0], size[1])


class VariantError(ValueError):
    """A variant specification is invalid; the message names the field and what is valid."""


# Physical limits of what the Fetch scene can hold: the gripper pushes objects of a few
# centimetres to a few kilograms on a 0.5 x 0.7 m table. Outside them MuJoCo either runs out of
# memory, goes unstable, or trains on a scene no gripper can act on.
SIZE_RANGE = (0.005, 0.15)  # object half-extents, metres
MASS_RANGE = (0.01, 50.0)  # kg
FRICTION_MAX = 5.0
DAMPING_MAX = 10.0
OBSTACLE_SIZE_RANGE = (0.005, 0.2)
MAX_OBSTACLES = 8
MAX_DESCRIPTION = 200
# Names appear in file names, gym ids and the model: letters, digits and a few separators only.
NAME_CHARS = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789-_")
SURFACE_NAME_CHARS = NAME_CHARS | set(" .()+")


def _text(value: object, source: str, where: str, *, allowed: set[str] | None = None,
          allowed_text: str = "", limit: int = MAX_DESCRIPTION, empty: bool = False) -> str:
    """A plain string: no control characters, no markup, limited length; with ``allowed``, only
    those characters (``allowed_text`` says which, for the message)."""
    if not isinstance(value, str) or (not value and not empty):
        shown = repr(value)[:60]
        raise _fail(source, where, f"expected a{'' if empty else ' non-empty'} string, got "
                                   f"{type(value).__name__} {shown}")
    if len(value) > limit:
        raise _fail(source, where, f"at most {limit} characters, got {len(value)}")
    if allowed is not None:
        if set(value) - allowed:
            raise _fail(source, where, f"{value[:60]!r} may use {allowed_text} only")
        return value
    if any(not c.isprintable() for c in value) or any(c in value for c in "<>&") or "--" in value:
        raise _fail(source, where, "may not hold control characters, '<', '>', '&' or '--'")
    return value


@dataclass(frozen=True)
class ObjectSpec:
    """The manipulated object: one of ``SHAPES``, with half-extents in metres.

    ``friction`` is the object's side of its contacts with the gripper and the obstacles, where
    MuJoCo uses the larger of the two geoms' values; on the table the surface's friction rules
    (see :class:`SurfaceSpec`)."""

    shape: str = "box"
    size: tuple[float, ...] = (0.025, 0.025, 0.025)
    mass: float = 2.0
    friction: float = 1.0
    damping: float = 0.01
    rgba: tuple[float, float, float, float] = (0.8, 0.2, 0.2, 1.0)

    @property
    def half_height(self) -> float:
        """Height of the object's centre above the table when resting upright."""
        return self.size[-1] if self.shape != "cylinder" else self.size[1]

    @property
    def footprint_radius(self) -> float:
        """Radius of a circle on the table that contains the object's footprint in any yaw."""
        return footprint_radius(self.shape, self.size)


@dataclass(frozen=True)
class SurfaceSpec:
    """The table top: a name for people and the sliding friction of the object-table contact.

    The model declares that contact as an explicit MuJoCo ``<pair>`` with ``friction``, so it is
    used as it is, whatever the object's own friction (without it MuJoCo would take the larger of
    the two, and a surface slipperier than the object would have no effect)."""

    name: str = "wood"
    friction: float = 1.0
    rgba: tuple[float, float, float, float] = (0.6, 0.45, 0.3, 1.0)


@dataclass(frozen=True)
class ObstacleSpec:
    """A fixed obstacle on the table; ``xy`` is its centre relative to the workspace centre."""

    xy: tuple[float, float]
    shape: str = "box"
    size: tuple[float, ...] = (0.02, 0.02, 0.04)

    @property
    def footprint_radius(self) -> float:
        """Radius of a circle that contains the obstacle's footprint."""
        return footprint_radius(self.shape, self.size)


@dataclass(frozen=True)
class VariantSpec:
    """One environment variant of a task (a primitive M_p or a target env-k)."""

    name: str
    task: str
    role: str
    description: str
    object: ObjectSpec
    surface: SurfaceSpec
    obstacles: tuple[ObstacleSpec, ...] = field(default_factory=tuple)

    @property
    def table_contact_friction(self) -> float:
        """The sliding friction MuJoCo uses between the object and the table."""
        return self.surface.friction

    @property
    def gym_id(self) -> str:
        """The registered gymnasium id, e.g. ``dmfbench/Push-env-3-v0``."""
        return f"dmfbench/{self.task.capitalize()}-{self.name}-v0"

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (tuples become lists)."""
        return dataclasses.asdict(self)


def _fail(source: str, where: str, message: str) -> VariantError:
    return VariantError(f"{source}: {where}: {message}")


def _number(value: object, source: str, where: str, *, minimum: float | None = None,
            positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _fail(source, where, f"expected a finite number, got {value!r}")
    if positive and value <= 0:
        raise _fail(source, where, f"must be > 0, got {value!r}")
    if minimum is not None and value < minimum:
        raise _fail(source, where, f"must be >= {minimum}, got {value!r}")
    return float(value)


def _numbers(value: object, source: str, where: str, count: int | tuple[int, ...],
             positive: bool = False) -> tuple[float, ...]:
    counts = (count,) if isinstance(count, int) else count
    if not isinstance(value, (list, tuple)) or len(value) not in counts:
        want = " or ".join(str(c) for c in counts)
        raise _fail(source, where, f"expected a list of {want} numbers, got {value!r}")
    return tuple(_number(v, source, f"{where}[{i}]", positive=positive) for i, v in enumerate(value))


def _ranged(value: object, bounds: tuple[float, float], source: str, where: str,
            unit: str = "") -> float:
    number = _number(value, source, where)
    low, high = bounds
    if not low <= number <= high or (low > 0 and number <= 0):
        raise _fail(source, where, f"must be in [{low:g}, {high:g}]{' ' + unit if unit else ''}, "
                                   f"got {value!r}")
    return number


def _within(values: tuple[float, ...], bounds: tuple[float, float], source: str, where: str,
            unit: str) -> None:
    for i, v in enumerate(values):
        if not bounds[0] <= v <= bounds[1]:
            raise _fail(source, f"{where}[{i}]", f"must be in [{bounds[0]:g}, {bounds[1]:g}] "
                                                 f"{unit}, got {v!r}")


def _colour(value: object, source: str, where: str) -> tuple[float, float, float, float]:
    rgba = _numbers(value, source, where, 4)
    _within(rgba, (0.0, 1.0), source, where, "(colour components)")
    return (rgba[0], rgba[1], rgba[2], rgba[3])


def _string(value: object, source: str, where: str, valid: tuple[str, ...] | None = None) -> str:
    if not isinstance(value, str) or not value:
        raise _fail(source, where, f"expected a non-empty string, got {value!r}")
    if valid is not None and value not in valid:
        raise _fail(source, where, f"unknown value {value!r}; valid: {', '.join(valid)}")
    return value


def _check_keys(table: dict[str, Any], allowed: set[str], source: str, where: str) -> None:
    if not isinstance(table, dict):
        raise _fail(source, where, f"expected a table, got {type(table).__name__}")
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise _fail(source, where, f"unknown field {unknown[0]!r}; valid: {', '.join(sorted(allowed))}")


def object_from_dict(data: dict[str, Any], source: str, where: str) -> ObjectSpec:
    """Build and validate an :class:`ObjectSpec` from a plain dict (e.g. a TOML table)."""
    default = ObjectSpec()
    _check_keys(data, {f.name for f in dataclasses.fields(ObjectSpec)}, source, where)
    shape = _string(data.get("shape", default.shape), source, f"{where}.shape", tuple(SHAPES))
    size = _numbers(data.get("size", default.size), source, f"{where}.size", len(SHAPES[shape]),
                    positive=True)
    _within(size, SIZE_RANGE, source, f"{where}.size", "m (half-extents)")
    return ObjectSpec(
        shape=shape,
        size=size,
        mass=_ranged(data.get("mass", default.mass), MASS_RANGE, source, f"{where}.mass", "kg"),
        friction=_ranged(data.get("friction", default.friction), (0.0, FRICTION_MAX), source,
                         f"{where}.friction"),
        damping=_ranged(data.get("damping", default.damping), (0.0, DAMPING_MAX), source,
                        f"{where}.damping"),
        rgba=_colour(data.get("rgba", default.rgba), source, f"{where}.rgba"),
    )


def surface_from_dict(data: dict[str, Any], source: str, where: str) -> SurfaceSpec:
    """Build and validate a :class:`SurfaceSpec` from a plain dict."""
    default = SurfaceSpec()
    _check_keys(data, {f.name for f in dataclasses.fields(SurfaceSpec)}, source, where)
    return SurfaceSpec(
        name=_text(data.get("name", default.name), source, f"{where}.name",
                   allowed=SURFACE_NAME_CHARS, limit=40,
                   allowed_text="letters, digits, spaces and - _ . ( ) +"),
        friction=_ranged(data.get("friction", default.friction), (0.0, FRICTION_MAX), source,
                         f"{where}.friction"),
        rgba=_colour(data.get("rgba", default.rgba), source, f"{where}.rgba"),
    )


def obstacle_from_dict(data: dict[str, Any], source: str, where: str) -> ObstacleSpec:
    """Build and validate an :class:`ObstacleSpec` from a plain dict."""
    _check_keys(data, {f.name for f in dataclasses.fields(ObstacleSpec)}, source, where)
    if "xy" not in data:
        raise _fail(source, f"{where}.xy", "missing; give the centre [dx, dy] in metres")
    shape = _string(data.get("shape", "box"), source, f"{where}.shape", tuple(OBSTACLE_SHAPES))
    size = _numbers(data.get("size", ObstacleSpec((0, 0)).size if shape == "box" else (0.02, 0.04)),
                    source, f"{where}.size", len(OBSTACLE_SHAPES[shape]), positive=True)
    _within(size, OBSTACLE_SIZE_RANGE, source, f"{where}.size", "m (half-extents)")
    xy = _numbers(data["xy"], source, f"{where}.xy", 2)
    return ObstacleSpec(xy=(xy[0], xy[1]), shape=shape, size=size)


def variant_from_dict(data: dict[str, Any], source: str, where: str) -> VariantSpec:
    """Build and validate a :class:`VariantSpec` from a plain dict (one ``[[variant]]`` table)."""
    allowed = {"name", "task", "role", "description", "object", "surface", "obstacles"}
    _check_keys(data, allowed, source, where)
    name = _text(data.get("name"), source, f"{where}.name", allowed=NAME_CHARS, limit=40,
                 allowed_text="ASCII letters, digits, '-' and '_'")
    where = f"variant {name!r}"
    obstacles = data.get("obstacles", [])
    if not isinstance(obstacles, list):
        raise _fail(source, f"{where}.obstacles", "expected a list of tables")
    if len(obstacles) > MAX_OBSTACLES:
        raise _fail(source, f"{where}.obstacles", f"at most {MAX_OBSTACLES}, got {len(obstacles)}")
    return VariantSpec(
        name=name,
        task=_string(data.get("task"), source, f"{where}.task", TASKS),
        role=_string(data.get("role", "target"), source, f"{where}.role", ROLES),
        description=_text(data.get("description", ""), source, f"{where}.description",
                          empty=True),
        object=object_from_dict(data.get("object", {}), source, f"{where}.object"),
        surface=surface_from_dict(data.get("surface", {}), source, f"{where}.surface"),
        obstacles=tuple(obstacle_from_dict(o, source, f"{where}.obstacles[{i}]")
                        for i, o in enumerate(obstacles)),
    )
