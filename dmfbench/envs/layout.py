"""Where things may be placed on the table: obstacle clearance for object, goal and gripper.

One piece of geometry serves both the environment (rejection sampling of object and goal) and
validation of user variant files (an obstacle that blocks the goal region is an error).
"""

from __future__ import annotations

import numpy as np

from dmfbench.envs.spec import VariantError, VariantSpec
from dmfbench.envs.tasks import TaskSpec

# Extra gap between an object's footprint and an obstacle's, so a sample never starts in contact.
CLEARANCE_MARGIN = 0.01
# Radius kept free around the gripper's start: the gripper fingers are about 3 cm across.
GRIPPER_RADIUS = 0.04
# A goal (or object) region with less than this share of free area is rejected as blocked.
MIN_FREE_FRACTION = 0.5


def obstacle_centres(variant: VariantSpec, task: TaskSpec) -> np.ndarray:
    """World xyz of each obstacle's centre, shape (k, 3); (0, 3) when there are none."""
    centre = np.asarray(task.workspace_centre)
    rows = [(centre[0] + o.xy[0], centre[1] + o.xy[1], task.table_top + o.size[-1])
            for o in variant.obstacles]
    return np.asarray(rows, dtype=np.float64).reshape(-1, 3)


def is_free(xy: np.ndarray, variant: VariantSpec, task: TaskSpec, radius: float) -> np.ndarray:
    """Whether a disc of ``radius`` at each xy (shape (..., 2)) keeps clear of every obstacle."""
    xy = np.asarray(xy, dtype=np.float64)
    free = np.ones(xy.shape[:-1], dtype=bool)
    centres = obstacle_centres(variant, task)
    for obstacle, c in zip(variant.obstacles, centres):
        gap = radius + obstacle.footprint_radius + CLEARANCE_MARGIN
        free &= np.linalg.norm(xy - c[:2], axis=-1) > gap
    return free


def free_fraction(lower: np.ndarray, upper: np.ndarray, variant: VariantSpec, task: TaskSpec,
                  radius: float, resolution: int = 61) -> float:
    """Share of the square [lower, upper] where a disc of ``radius`` is clear of obstacles."""
    xs = np.linspace(lower[0], upper[0], resolution)
    ys = np.linspace(lower[1], upper[1], resolution)
    grid = np.stack(np.meshgrid(xs, ys), axis=-1)
    return float(is_free(grid, variant, task, radius).mean())


def validate_layout(variant: VariantSpec, task: TaskSpec, source: str) -> None:
    """Raise :class:`VariantError` if obstacles leave the table, the gripper, or the goal region."""
    lo_table = np.asarray(task.table_pos[:2]) - np.asarray(task.table_size[:2])
    hi_table = np.asarray(task.table_pos[:2]) + np.asarray(task.table_size[:2])
    for i, c in enumerate(obstacle_centres(variant, task)):
        where = f"variant {variant.name!r}.obstacles[{i}]"
        if np.any(c[:2] < lo_table) or np.any(c[:2] > hi_table):
            raise VariantError(f"{source}: {where}.xy: obstacle lies off the table")
    if not bool(is_free(np.asarray(task.workspace_centre), variant, task, GRIPPER_RADIUS)):
        raise VariantError(f"{source}: variant {variant.name!r}.obstacles: an obstacle covers the "
                           "gripper's start position (workspace centre)")
    radius = variant.object.footprint_radius
    for label, (lo, hi) in (("goal", task.goal_region()), ("object start", task.object_region())):
        share = free_fraction(lo, hi, variant, task, radius)
        if share < MIN_FREE_FRACTION:
            raise VariantError(
                f"{source}: variant {variant.name!r}.obstacles: obstacles cover the {label} region "
                f"(only {share:.0%} free, need >= {MIN_FREE_FRACTION:.0%}); move or shrink them")
