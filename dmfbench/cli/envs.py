"""``dmfbench envs ...`` and ``dmfbench methods list``: the environment suite and the methods."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from dmfbench.cli.app import console, envs_app, methods_app
from dmfbench.cli.options import (
    JsonOpt,
    OldSeedOpt,
    TaskOpt,
    VariantsOpt,
    _add_row,
    _choice,
    _load_variants,
    _path_option,
    _renamed,
    _table,
    user_errors,
)
from dmfbench.envs import TASK_SPECS


@envs_app.command("list")
@user_errors
def envs_list(task: Annotated[str | None, _choice("--task", "-t", names=TASK_SPECS,
                                                  help="one task (default: all)")] = None,
              as_json: JsonOpt = False,
              variants: VariantsOpt = None,
              results: Annotated[Path | None, _path_option(
                  "--results", "-r", help="a results folder whose transfer matrix (`primitives "
                                          "zero-shot`) adds each target's zero-shot success")]
              = None) -> None:
    """List every variant: task, name, role, object, surface, contact friction, obstacles.

    Example: dmfbench envs list --task push -r results/quick
    """
    from dmfbench.envs import list_variants
    from dmfbench.experiments.transfer import zero_shot_means

    _load_variants(variants)
    zero_shot = zero_shot_means(results) if results is not None else {}
    rows: list[dict[str, Any]] = [
            {"task": v.task, "name": v.name, "role": v.role, "object": v.object.shape,
             "object_mass": v.object.mass, "surface": v.surface.name,
             "surface_friction": v.surface.friction,
             "object_friction": v.object.friction,
             "table_contact_friction": v.table_contact_friction,
             "obstacles": len(v.obstacles), "gym_id": v.gym_id, "description": v.description,
             **({"zero_shot": zero_shot.get((v.task, v.name), {})} if results is not None
                else {})}
            for v in list_variants(task)]
    if as_json:
        typer.echo(json.dumps(rows, indent=2))
        return
    table = _table("dmfbench environment suite")
    # Narrow columns, one line a variant in 80 columns; the gym id is in --json and envs show.
    # The variant's name whole (it is what commands take); a long surface name folds instead.
    table.add_column("variant", no_wrap=True)
    for col in ("role", "object", "kg", "fric.", "surface", "table", "obs."):
        table.add_column(col, overflow="fold")
    for r in rows:
        _add_row(table, f"{r['task']}/{r['name']}", r["role"], r["object"],
                 f"{r['object_mass']:g}", f"{r['object_friction']:g}", r["surface"],
                 f"{r['table_contact_friction']:g}", r["obstacles"])
    console.print(table)
    if results is not None:
        _print_zero_shot(rows, results)
    console.print("kg: the object's mass; fric.: the object's friction; table: the object-table "
                  "friction MuJoCo uses (the surface's, set by an explicit contact pair). The "
                  "object's own friction applies against the gripper and obstacles (MuJoCo takes "
                  "the larger value there); obs.: fixed obstacles on the table. Gym ids: "
                  "dmfbench/<Task>-<variant>-v0 (--json lists them).", highlight=False)


def _print_zero_shot(rows: list[dict[str, Any]], results: Path) -> None:
    """The targets' zero-shot success per primitive, as a second table."""
    measured = [r for r in rows if r["zero_shot"]]
    if not measured:
        console.print(f"(no transfer matrix in {results} for these variants: `dmfbench "
                      "primitives zero-shot -r FOLDER --envs ...` measures one)", highlight=False)
        return
    names = list(dict.fromkeys(p for r in measured for p in r["zero_shot"]))
    table = _table(f"zero-shot success on each target (mean over seeds), from {results}")
    for col in ("target", *names):
        table.add_column(col)
    for r in measured:
        _add_row(table, f"{r['task']}/{r['name']}",
                 *(f"{r['zero_shot'][p]:.2f}" if p in r["zero_shot"] else "" for p in names))
    console.print(table)
    console.print("Each primitive's deterministic policy before any training on the target "
                  "(`dmfbench primitives zero-shot` measures it).", highlight=False)


@envs_app.command("show")
@user_errors
def envs_show(name: Annotated[str, typer.Argument(help="variant name, e.g. env-3")],
              task: TaskOpt = "push",
              as_json: JsonOpt = False,
              variants: VariantsOpt = None) -> None:
    """Show a variant's full spec, its contact friction and its observation/action dimensions.

    Example: dmfbench envs show env-3 --task push
    """
    import gymnasium as gym
    from gymnasium import spaces

    from dmfbench.envs import get_task, get_variant
    from dmfbench.envs.fetch import fetch_env
    from dmfbench.envs.probe import table_contact_friction

    _load_variants(variants)
    spec = get_variant(task, name)
    env = gym.make(spec.gym_id)
    base = fetch_env(env)
    obs_space = env.observation_space
    assert isinstance(obs_space, spaces.Dict)
    info = {**spec.to_dict(), "gym_id": spec.gym_id,
            "observation_dims": {k: list(obs_space[k].shape or ()) for k in obs_space.spaces},
            "action_dims": list(env.action_space.shape or ()),
            "max_episode_steps": get_task(task).max_episode_steps,
            "success_threshold_m": base.distance_threshold,
            "table_contact_friction": table_contact_friction(base.model),
            "obstacle_positions": base.obstacle_positions.tolist()}
    env.close()
    if as_json:
        typer.echo(json.dumps(info, indent=2))
        return
    table = Table(title=f"{task} {name} ({spec.gym_id})", show_header=False)
    table.add_column("field", style="bold")
    table.add_column("value")
    for key, value in _flatten(info):
        _add_row(table, key, value)
    console.print(table)


def _rounded(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_rounded(v) for v in value) + "]"
    return str(value)


def _flatten(data: dict[str, Any], prefix: str = "") -> list[tuple[str, str]]:
    """``a.b``-keyed rows of a nested spec, numbers rounded for reading (``--json`` is exact)."""
    rows: list[tuple[str, str]] = []
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            rows += _flatten(value, f"{name}.")
        elif isinstance(value, (list, tuple)) and value and isinstance(value[0], dict):
            for i, item in enumerate(value):
                rows += _flatten(item, f"{name}[{i}].")
        else:
            rows.append((name, _rounded(value)))
    return rows


@envs_app.command("render")
@user_errors
def envs_render(name: Annotated[str, typer.Argument(help="variant name, e.g. env-1")],
                task: TaskOpt = "push",
                output: Annotated[Path, _path_option(
                    "--out", "-o", "--output", help="the PNG to write")] = Path("variant.png"),
                width: Annotated[int, typer.Option(help="image width in pixels (16-4096)")] = 640,
                height: Annotated[int, typer.Option(help="image height in pixels (16-4096)")] = 480,
                episode_seed: Annotated[int, typer.Option(
                    "--episode-seed", help="seed of the reset that places object and goal")] = 0,
                old_seed: OldSeedOpt = None,
                variants: VariantsOpt = None) -> None:
    """Render a headless picture of a variant (needs OSMesa or EGL; the `render` extra).

    Example: dmfbench envs render env-1 --task push -o bread.png
    """
    from dmfbench.experiments.render import render_variant

    seed = _renamed(episode_seed, old_seed, "--seed", "--episode-seed")
    _load_variants(variants)
    path = render_variant(task, name, output, width, height, seed)
    typer.echo(f"wrote {path}")


@envs_app.command("xml")
@user_errors
def envs_xml(write: Annotated[bool, typer.Option(help="regenerate envs_xml/*.xml")] = False,
             link: Annotated[bool, typer.Option(
                 help="link envs_xml/fetch_assets to gymnasium-robotics' robot assets")] = False,
             folder: Annotated[Path, _path_option(help="the envs_xml folder")] = Path("envs_xml"),
             variants: VariantsOpt = None) -> None:
    """Check (default), regenerate or make viewable the variants' MuJoCo XML files.

    Example: dmfbench envs xml --link && python -m mujoco.viewer --mjcf=envs_xml/push-env-3.xml
    """
    from dmfbench.envs import load_variants_file
    from dmfbench.envs.mjcf import link_assets, variant_xml, xml_filename
    from dmfbench.envs.suite import builtin_variants
    from dmfbench.safe_io import atomic_write_text, read_text

    specs = builtin_variants() + (load_variants_file(variants) if variants else [])
    stale = []
    for spec in specs:
        path = folder / xml_filename(spec)
        text = variant_xml(spec)
        if write:
            atomic_write_text(path, text)  # a link there is replaced, never written through
        elif not path.is_file() or read_text(path) != text:
            stale.append(str(path))
    if link:
        typer.echo(f"linked {link_assets(folder)}")
    if stale:
        raise ValueError(f"out of date: {', '.join(stale)}; run `dmfbench envs xml --write`")
    typer.echo(f"{len(specs)} variant files in {folder} are "
               f"{'written' if write else 'up to date'}")


@methods_app.command("list")
def methods_list() -> None:
    """List the methods, one line each (dmfN / dmfN-mgr work for any N >= 2).

    Example: dmfbench methods list
    """
    from dmfbench.rl.methods import listed_methods

    table = Table(title="methods")
    table.add_column("method")
    table.add_column("what it is")
    for method in listed_methods():
        _add_row(table, method.name, method.description)
    console.print(table)
