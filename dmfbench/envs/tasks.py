"""The Fetch tasks and the geometry of their workspaces: the paper's push and slide, and
pick-and-place (an extension the paper does not measure).

The numbers mirror gymnasium-robotics' FetchPush-v4, FetchSlide-v4 and FetchPickAndPlace-v4
(``push.py``, ``slide.py``, ``pick_and_place.py`` and their XML) so that a primitive with the
stock object and surface *is* the stock task. Positions are world coordinates in metres.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TaskSpec:
    """Scene layout and sampling parameters of one Fetch task."""

    name: str
    title: str
    robot_slide0: float
    gripper_extra_height: float
    target_offset: tuple[float, float, float]
    obj_range: float
    target_range: float
    distance_threshold: float
    floor_pos: tuple[float, float, float]
    floor_size: tuple[float, float, float]
    table_pos: tuple[float, float, float]
    table_size: tuple[float, float, float]
    # Initial gripper xy after the robot's setup (measured from gymnasium-robotics); object and goal
    # sampling are centred on it, and obstacle ``xy`` offsets are relative to it.
    workspace_centre: tuple[float, float]
    # Where the object waits while the robot moves into place at setup (as in the stock XML's
    # initial qpos), so the gripper never knocks it over; each reset then moves it.
    object_park_xy: tuple[float, float] = (1.25, 0.53)
    max_episode_steps: int = 50
    # Push and slide keep the fingers closed; pick-and-place opens and closes them (the 4th
    # action), and half of its goals float above the table (up to 45 cm).
    block_gripper: bool = True
    target_in_the_air: bool = False
    # Whether the paper's Table I measures this task (grids and reproduce default to those).
    in_paper: bool = True

    @property
    def table_top(self) -> float:
        """Height of the table's surface."""
        return self.table_pos[2] + self.table_size[2]

    def goal_region(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper xy corners of the square that goals are sampled from."""
        centre = np.asarray(self.workspace_centre) + np.asarray(self.target_offset[:2])
        return centre - self.target_range, centre + self.target_range

    def object_region(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper xy corners of the square that initial object positions are sampled from."""
        centre = np.asarray(self.workspace_centre)
        return centre - self.obj_range, centre + self.obj_range


PUSH = TaskSpec(
    name="push",
    title="Push",
    robot_slide0=0.405,
    gripper_extra_height=0.0,
    target_offset=(0.0, 0.0, 0.0),
    obj_range=0.15,
    target_range=0.15,
    distance_threshold=0.05,
    floor_pos=(0.8, 0.75, 0.0),
    floor_size=(0.85, 0.70, 1.0),
    table_pos=(1.3, 0.75, 0.2),
    table_size=(0.25, 0.35, 0.2),
    workspace_centre=(1.3631, 0.7491),
)

SLIDE = TaskSpec(
    name="slide",
    title="Sliding",
    robot_slide0=0.05,
    gripper_extra_height=-0.02,
    target_offset=(0.4, 0.0, 0.0),
    obj_range=0.1,
    target_range=0.3,
    distance_threshold=0.05,
    floor_pos=(1.0, 0.75, 0.0),
    floor_size=(1.05, 0.7, 1.0),
    table_pos=(1.32441906, 0.75018422, 0.2),
    table_size=(0.625, 0.45, 0.2),
    workspace_centre=(1.0133, 0.7492),
    object_park_xy=(1.7, 1.1),
)

# FetchPickAndPlace's scene is push's (pick_and_place.xml = push.xml plus finger actuators); the
# gripper starts 20 cm higher, opens and closes, and half of the goals float.
PICK = dataclasses.replace(
    PUSH,
    name="pick",
    title="Pick and place",
    gripper_extra_height=0.2,
    workspace_centre=(1.3419, 0.7491),
    block_gripper=False,
    target_in_the_air=True,
    in_paper=False,
)

TASK_SPECS: dict[str, TaskSpec] = {"push": PUSH, "slide": SLIDE, "pick": PICK}


def paper_tasks() -> list[str]:
    """The tasks the paper's Table I measures, in registry order."""
    return [name for name, spec in TASK_SPECS.items() if spec.in_paper]


def get_task(name: str) -> TaskSpec:
    """The :class:`TaskSpec` called ``name``; a clear error lists the valid names otherwise."""
    try:
        return TASK_SPECS[name]
    except KeyError:
        raise ValueError(f"unknown task {name!r}; valid: {', '.join(TASK_SPECS)}") from None


def task_title(task: str) -> str:
    """The task's name in Table I ("Push", "Sliding"), from the task registry."""
    return TASK_SPECS[task].title if task in TASK_SPECS else task
