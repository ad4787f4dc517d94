"""MuJoCo XML (MJCF) for a variant, and where the Fetch robot's assets come from.

The robot (``robot.xml``), its meshes and textures are not copied: every generated file includes
them from the installed gymnasium-robotics through a folder link named ``fetch_assets`` that sits
beside the XML. ``dmfbench envs xml --link`` makes that link in ``envs_xml/`` so a user can open a
file with ``python -m mujoco.viewer --mjcf=envs_xml/push-env-3.xml``; at run time the environment
writes its XML into a cache folder that holds the same link.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import os
from pathlib import Path

from dmfbench.envs.layout import obstacle_centres
from dmfbench.envs.spec import ObjectSpec, ObstacleSpec, VariantSpec
from dmfbench.envs.tasks import TaskSpec, get_task
from dmfbench.safe_io import RecordError, atomic_write_text, read_text

ASSETS_LINK = "fetch_assets"


def fetch_assets_dir() -> Path:
    """The ``envs/assets`` folder of the installed gymnasium-robotics."""

    # Its import prints a notice about Adroit envs, which dmfbench does not use.
    with contextlib.redirect_stderr(io.StringIO()):
        import gymnasium_robotics

    return Path(gymnasium_robotics.__file__).parent / "envs" / "assets"


def _comment(text: str) -> str:
    """User text made inert inside an XML comment: no markup, no '--' (which would end it), no
    control characters. Variant files are validated already; this also covers specs built in
    Python."""
    clean = "".join(c if c.isprintable() else " " for c in text)
    clean = clean.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    while "--" in clean:
        clean = clean.replace("--", "- -")
    return clean.rstrip("-")


def _fmt(values: tuple[float, ...] | list[float]) -> str:
    return " ".join(f"{v:.6g}" for v in values)


def _object_geoms(obj: ObjectSpec) -> list[str]:
    """Geoms of the object body; the first is named ``object0`` as the Fetch code expects."""
    fr = f'friction="{obj.friction:.6g} 0.005 0.0001"'
    rgba = f'rgba="{_fmt(obj.rgba)}"'
    common = f'condim="3" {fr} {rgba}'
    if obj.shape in ("box", "cereal_box"):
        return [f'<geom name="object0" type="box" size="{_fmt(obj.size)}" mass="{obj.mass:.6g}" '
                f'{common}/>']
    if obj.shape == "cylinder":
        return [f'<geom name="object0" type="cylinder" size="{_fmt(obj.size)}" '
                f'mass="{obj.mass:.6g}" {common}/>']
    if obj.shape == "bread":
        # A loaf: a rectangular base (the tin's shape) under a domed crust.
        hl, hw, hh = obj.size
        base = (hl, hw, 0.6 * hh)
        crown = (0.97 * hl, 0.97 * hw, 0.8 * hh)
        return [
            f'<geom name="object0" type="box" size="{_fmt(base)}" pos="0 0 {-0.4 * hh:.6g}" '
            f'mass="{0.7 * obj.mass:.6g}" {common}/>',
            f'<geom name="object0_crown" type="ellipsoid" size="{_fmt(crown)}" '
            f'pos="0 0 {0.2 * hh:.6g}" mass="{0.3 * obj.mass:.6g}" {common}/>',
        ]
    if obj.shape == "lemon":
        # An ellipsoid with a small nub at each end of its long axis.
        a, b, c = obj.size
        tip = 0.22 * min(b, c)
        return [
            f'<geom name="object0" type="ellipsoid" size="{_fmt(obj.size)}" '
            f'mass="{0.96 * obj.mass:.6g}" {common}/>',
            f'<geom name="object0_tip0" type="sphere" size="{tip:.6g}" pos="{a - 0.3 * tip:.6g} 0 0" '
            f'mass="{0.02 * obj.mass:.6g}" {common}/>',
            f'<geom name="object0_tip1" type="sphere" size="{tip:.6g}" '
            f'pos="{-(a - 0.3 * tip):.6g} 0 0" mass="{0.02 * obj.mass:.6g}" {common}/>',
        ]
    raise ValueError(f"unknown object shape {obj.shape!r}")


def object_geom_names(obj: ObjectSpec) -> list[str]:
    """Names of the object's geoms, in the order ``_object_geoms`` writes them."""
    return [g.split('name="', 1)[1].split('"', 1)[0] for g in _object_geoms(obj)]


def _obstacle_body(index: int, obstacle: ObstacleSpec, xyz: tuple[float, float, float]) -> str:
    return (
        f'\t\t<body name="obstacle{index}" pos="{_fmt(xyz)}">\n'
        f'\t\t\t<geom name="obstacle{index}" type="{obstacle.shape}" size="{_fmt(obstacle.size)}" '
        f'condim="3" rgba="0.3 0.3 0.35 1"/>\n'
        f'\t\t\t<site name="obstacle{index}" pos="0 0 0" size="0.01" rgba="0 0 0 0"/>\n'
        f'\t\t</body>\n'
    )


def variant_xml(variant: VariantSpec) -> str:
    """The MJCF text of a variant; deterministic, so the files in ``envs_xml/`` can be checked."""

    task: TaskSpec = get_task(variant.task)
    obj, surface = variant.object, variant.surface
    object_z = task.table_top + obj.half_height
    geoms = "\n".join(f"\t\t\t{g}" for g in _object_geoms(obj))
    obstacles = "".join(
        _obstacle_body(i, o, tuple(c))
        for i, (o, c) in enumerate(zip(variant.obstacles, obstacle_centres(variant, task))))
    # A gripper that opens and closes (pick-and-place) has the stock position actuators on its
    # fingers; push and slide keep the fingers blocked and have none.
    fingers = "" if task.block_gripper else "".join(
        f'\n\t\t<position ctrllimited="true" ctrlrange="0 0.2" '
        f'joint="robot0:{side}_gripper_finger_joint" kp="30000" '
        f'name="robot0:{side}_gripper_finger_joint" user="1"/>' for side in ("l", "r"))
    actuators = f"<actuator>{fingers}\n\t</actuator>" if fingers else "<actuator/>"
    pairs = "\n".join(
        f'\t\t<pair geom1="{name}" geom2="table0" condim="3" '
        f'friction="{surface.friction:.6g} {surface.friction:.6g} 0.005 0.0001 0.0001"/>'
        for name in object_geom_names(obj))
    return f"""<?xml version="1.0" encoding="utf-8"?>
<!-- dmfbench variant {_comment(variant.name)} of task {task.name}: {_comment(variant.description)}
     Generated by dmfbench from its variant spec; `dmfbench envs xml` checks it and, with its
     write option, regenerates it (no double hyphen may appear inside an XML comment).
     The Fetch robot is included from the installed gymnasium-robotics through the link
     {ASSETS_LINK}/ beside this file (made by `dmfbench envs xml` with its link option). -->
<mujoco model="dmfbench-{task.name}-{_comment(variant.name).replace('"', "")}">
\t<compiler angle="radian" coordinate="local" meshdir="{ASSETS_LINK}/stls/fetch" texturedir="{ASSETS_LINK}/textures"/>
\t<option timestep="0.002">
\t\t<flag warmstart="enable"/>
\t</option>

\t<include file="{ASSETS_LINK}/fetch/shared.xml"/>

\t<worldbody>
\t\t<geom name="floor0" pos="{_fmt(task.floor_pos)}" size="{_fmt(task.floor_size)}" type="plane" condim="3" material="floor_mat"/>
\t\t<body name="floor0" pos="{_fmt(task.floor_pos)}">
\t\t\t<site name="target0" pos="0 0 0.5" size="0.02 0.02 0.02" rgba="1 0 0 1" type="sphere"/>
\t\t</body>

\t\t<include file="{ASSETS_LINK}/fetch/robot.xml"/>

\t\t<body name="table0" pos="{_fmt(task.table_pos)}">
\t\t\t<!-- surface: {_comment(surface.name)} -->
\t\t\t<geom name="table0" size="{_fmt(task.table_size)}" type="box" condim="3" mass="2000" friction="{surface.friction:.6g} 0.005 0.0001" rgba="{_fmt(surface.rgba)}"/>
\t\t</body>
{obstacles}
\t\t<body name="object0" pos="{task.object_park_xy[0]:.6g} {task.object_park_xy[1]:.6g} {object_z:.6g}">
\t\t\t<!-- object: {obj.shape}, half-extents {_fmt(obj.size)} m, {obj.mass:.6g} kg -->
\t\t\t<joint name="object0:joint" type="free" damping="{obj.damping:.6g}"/>
{geoms}
\t\t\t<site name="object0" pos="0 0 0" size="0.02 0.02 0.02" rgba="1 0 0 1" type="sphere"/>
\t\t</body>

\t\t<light directional="true" ambient="0.2 0.2 0.2" diffuse="0.8 0.8 0.8" specular="0.3 0.3 0.3" castshadow="false" pos="0 0 4" dir="0 0 -1" name="light0"/>
\t</worldbody>

\t<contact>
\t\t<!-- The object-table contact uses the surface's friction as it is (without a pair MuJoCo takes the larger of the two geoms' frictions). -->
{pairs}
\t</contact>

\t{actuators}
</mujoco>
"""


def link_assets(folder: Path) -> Path:
    """Make ``folder/fetch_assets`` point at gymnasium-robotics' assets (idempotent, race-safe)."""
    folder.mkdir(parents=True, exist_ok=True)
    link = folder / ASSETS_LINK
    target = fetch_assets_dir()
    if link.is_symlink() and Path(os.readlink(link)) == target:
        return link
    tmp = folder / f".{ASSETS_LINK}.{os.getpid()}"
    if tmp.is_symlink() or tmp.exists():
        tmp.unlink()
    tmp.symlink_to(target, target_is_directory=True)
    os.replace(tmp, link)
    return link


def cache_dir() -> Path:
    """Where generated XML is written at run time (``$DMFBENCH_CACHE`` or ``~/.cache/dmfbench``)."""
    root = os.environ.get("DMFBENCH_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "dmfbench")
    return Path(root) / "mjcf"


def materialise(variant: VariantSpec) -> Path:
    """Write the variant's XML into the cache (content-addressed, atomic) and return its path."""
    text = variant_xml(variant)
    digest = hashlib.sha256(text.encode()).hexdigest()[:16]
    folder = cache_dir()
    link_assets(folder)
    path = folder / f"{variant.task}-{variant.name}-{digest}.xml"
    # The cache is verified, not trusted: an entry edited, truncated or replaced since it was
    # written (by another tool, a full disk, anyone) is written again from the spec.
    try:
        current = read_text(path) if path.is_file() and not path.is_symlink() else None
    except (OSError, RecordError):
        current = None
    if current != text:
        atomic_write_text(path, text)
    return path


def xml_filename(variant: VariantSpec) -> str:
    """The file name of a variant in ``envs_xml/``, e.g. ``push-env-3.xml``."""
    return f"{variant.task}-{variant.name}.xml"
