"""The environment suite on real MuJoCo: every variant builds, steps and differs as declared."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from dmfbench.envs import get_variant, list_variants, primitives
from dmfbench.envs.layout import is_free
from dmfbench.envs.mjcf import link_assets, variant_xml, xml_filename
from dmfbench.envs.tasks import get_task

VARIANTS = [(v.task, v.name) for v in list_variants()]


def _unwrapped(task: str, name: str) -> Any:
    return _raw(gym.make(get_variant(task, name).gym_id))


def _raw(env: gym.Env) -> Any:
    """The Fetch env under the wrappers: its MuJoCo model and data, utils and variant are no
    attributes of gymnasium's Env to a type checker."""
    return env.unwrapped


@pytest.mark.parametrize(("task", "name"), VARIANTS)
def test_variant_builds_checks_and_steps(task: str, name: str) -> None:
    spec = get_variant(task, name)
    env = gym.make(spec.gym_id)
    assert env.spec is not None and env.spec.max_episode_steps == 50
    check_env(env.unwrapped, skip_render_check=True)
    obs_a, info = env.reset(seed=123)
    obs_b, _ = env.reset(seed=123)
    for key in obs_a:
        np.testing.assert_array_equal(obs_a[key], obs_b[key])
    assert set(info) >= {"gripper_pos", "object_pos", "obstacle_pos"}
    env.action_space.seed(0)
    truncated = False
    for _ in range(50):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert reward in (-1.0, 0.0)
        assert not terminated
        np.testing.assert_allclose(info["object_pos"], obs["achieved_goal"])
        np.testing.assert_allclose(info["gripper_pos"], obs["observation"][:3])
        assert info["obstacle_pos"].shape == (len(spec.obstacles), 3)
    assert truncated  # the 50-step time limit
    assert _raw(env).distance_threshold == 0.05


@pytest.mark.parametrize("task", ["push", "slide"])
def test_spaces_identical_within_task(task: str) -> None:
    envs = [gym.make(v.gym_id) for v in list_variants(task)]
    assert len(primitives(task)) >= 3
    assert {v.name for v in list_variants(task, role="target")} >= {"env-1", "env-2", "env-3"}
    first = envs[0]
    for env in envs[1:]:
        assert env.observation_space == first.observation_space
        assert env.action_space == first.action_space


def _object_geoms(model: mujoco.MjModel) -> list[tuple[int, tuple[float, ...]]]:
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "object0")
    return [(int(model.geom_type[g]), tuple(np.round(model.geom_size[g], 5)))
            for g in range(model.ngeom) if model.geom_bodyid[g] == body]


def _table_friction(model: mujoco.MjModel) -> float:
    return float(model.geom_friction[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM,
                                                       "table0")][0])


@pytest.mark.parametrize("task", ["push", "slide"])
def test_compiled_models_really_differ(task: str) -> None:
    models = {v.name: _unwrapped(task, v.name).model for v in list_variants(task)}
    targets = [models[f"env-{i}"] for i in (1, 2, 3)]
    shapes = {tuple(_object_geoms(m)) for m in targets}
    assert len(shapes) == 3, "the three targets must have differently shaped objects"
    assert len({_table_friction(m) for m in targets}) == 3
    prims = [models[v.name] for v in primitives(task)]
    # Primitives share the object's shape but differ in dynamics.
    assert len({tuple(_object_geoms(m)) for m in prims}) == 1
    dynamics = {(_table_friction(m), float(m.body_mass[mujoco.mj_name2id(
        m, mujoco.mjtObj.mjOBJ_BODY, "object0")]), float(m.dof_damping[-1])) for m in prims}
    assert len(dynamics) == len(prims)
    # env-2 is a lemon (ellipsoid), env-1 a loaf with a domed crust, env-3 a box.
    assert _object_geoms(models["env-2"])[0][0] == mujoco.mjtGeom.mjGEOM_ELLIPSOID
    assert mujoco.mjtGeom.mjGEOM_ELLIPSOID in [g[0] for g in _object_geoms(models["env-1"])]
    assert _object_geoms(models["env-3"])[0][0] == mujoco.mjtGeom.mjGEOM_BOX


@pytest.mark.parametrize("task", ["push", "slide"])
def test_obstacles_exist_where_declared(task: str) -> None:
    with_obstacles = [v for v in list_variants(task, role="target") if v.obstacles]
    assert with_obstacles, "at least one target per task has obstacles"
    for v in list_variants(task):
        model = _unwrapped(task, v.name).model
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in range(model.ngeom)]
        assert sum(1 for n in names if n and n.startswith("obstacle")) == len(v.obstacles)


def test_gripper_collides_with_obstacle() -> None:
    env = gym.make("dmfbench/Push-env-2-v0")
    _, info = env.reset(seed=0)
    raw = _raw(env)
    model, data = raw.model, raw.data
    obstacle = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "obstacle0")
    target = info["obstacle_pos"][0]
    touched = False
    for _ in range(60):
        direction = target - raw._utils.get_site_xpos(model, data, "robot0:grip")
        direction[2] = 0.0
        raw.step(np.array([*np.clip(direction * 20, -1, 1)[:2], -0.3, 0.0]))
        for c in data.contact[: data.ncon]:
            pair = {int(c.geom1), int(c.geom2)}
            if obstacle in pair and any(model.geom_bodyid[g] > 0 and mujoco.mj_id2name(
                    model, mujoco.mjtObj.mjOBJ_BODY, model.geom_bodyid[g]).startswith("robot0")
                    for g in pair):
                touched = True
    assert touched, "the gripper should hit the obstacle, not pass through it"
    grip = raw._utils.get_site_xpos(model, data, "robot0:grip")
    assert np.linalg.norm(grip[:2] - target[:2]) > 0.02


@pytest.mark.parametrize(("task", "name"), [(v.task, v.name) for v in list_variants()
                                            if v.obstacles])
def test_sampling_never_lands_in_an_obstacle(task: str, name: str) -> None:
    env = gym.make(get_variant(task, name).gym_id)
    spec = _raw(env).variant
    for seed in range(100):
        obs, _ = env.reset(seed=seed)
        for xy in (obs["achieved_goal"][:2], obs["desired_goal"][:2]):
            assert is_free(xy, spec, get_task(task), spec.object.footprint_radius)


@pytest.mark.parametrize(("task", "name"), VARIANTS)
def test_envs_xml_files_are_current_and_load(task: str, name: str, tmp_path) -> None:
    from pathlib import Path

    spec = get_variant(task, name)
    committed = Path(__file__).parent.parent / "envs_xml" / xml_filename(spec)
    assert committed.read_text() == variant_xml(spec), "run `dmfbench envs xml --write`"
    # Opened from a folder with the assets link, as a user does with the viewer.
    copy = tmp_path / committed.name
    copy.write_text(committed.read_text())
    link_assets(tmp_path)
    model = mujoco.MjModel.from_xml_path(str(copy))
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "object0") >= 0


@pytest.mark.parametrize(("stock_id", "ours_id"), [("FetchPush-v4", "dmfbench/Push-p1-v0"),
                                                  ("FetchPickAndPlace-v4", "dmfbench/Pick-p1-v0")])
def test_stock_primitive_matches_the_stock_task(stock_id: str, ours_id: str) -> None:
    """p1 of push (pick) is the stock FetchPush-v4 (FetchPickAndPlace-v4) task: the same
    states, goals (in the air for half of pick's) and dynamics, fingers included."""
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    stock = gym.make(stock_id)
    ours = gym.make(ours_id)
    for seed in range(4):
        a, _ = stock.reset(seed=seed)
        b, _ = ours.reset(seed=seed)
        np.testing.assert_allclose(a["desired_goal"], b["desired_goal"], atol=1e-6)
        stock.action_space.seed(seed)
        for _ in range(50):
            action = stock.action_space.sample()
            a, *_ = stock.step(action)
            b, *_ = ours.step(action)
            np.testing.assert_allclose(a["observation"], b["observation"], atol=1e-6)


@pytest.mark.parametrize(("task", "name"), [("push", "env-3"), ("slide", "env-2"), ("push", "p1")])
def test_fast_observations_equal_the_stock_code(task: str, name: str) -> None:
    """dmfbench computes the Fetch observation from cached indices; it must equal the stock
    gymnasium-robotics computation exactly."""
    from gymnasium_robotics.envs.fetch import MujocoFetchEnv

    env = gym.make(get_variant(task, name).gym_id)
    env.reset(seed=7)
    env.action_space.seed(7)
    base = _raw(env)
    for _ in range(60):
        env.step(env.action_space.sample())
        ours = base.generate_mujoco_observations()
        stock = MujocoFetchEnv.generate_mujoco_observations(base)
        for a, b in zip(ours, stock):
            np.testing.assert_array_equal(np.asarray(a).ravel(), np.asarray(b).ravel())


def test_euler_angles_equal_the_stock_codes() -> None:
    """The observation's Euler angles (``euler_of``) are gymnasium-robotics' ``mat2euler`` bit
    for bit: on random rotations, and on both sides of its gimbal-lock branch (the first two
    entries of the last column at or near zero)."""
    from gymnasium_robotics.utils import rotations

    from dmfbench.envs.fetch import euler_of

    rng = np.random.default_rng(0)
    mats = [np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in range(2000)]
    for tiny in (0.0, 1e-17, -3e-16, 1e-15, 1e-9):
        for _ in range(20):
            m = rng.normal(size=(3, 3))
            m[1, 2], m[2, 2] = tiny * rng.normal(), tiny * rng.normal()
            mats.append(m)
    locked = 0
    for m in mats:
        ours, stock = euler_of(m.ravel()), rotations.mat2euler(m)
        assert ours.dtype == stock.dtype and np.array_equal(ours, stock), m
        locked += ours[0] == 0.0
    assert locked >= 40  # the gimbal-lock side was taken


@pytest.mark.parametrize(("task", "name"), [("push", "env-3"), ("slide", "env-2"), ("pick", "p1")])
def test_fast_actions_equal_the_stock_code(task: str, name: str) -> None:
    """dmfbench applies an action with the welds looked up once; the mocap targets and controls
    it writes must equal the stock gymnasium-robotics code's exactly, step after step (each
    step continues from the state the stock code left)."""
    from gymnasium_robotics.envs.fetch import MujocoFetchEnv

    env = gym.make(get_variant(task, name).gym_id)
    env.reset(seed=3)
    env.action_space.seed(3)
    base = _raw(env)
    for _ in range(60):
        action = env.action_space.sample()
        before = (base.data.mocap_pos.copy(), base.data.mocap_quat.copy(), base.data.ctrl.copy())
        MujocoFetchEnv._set_action(base, action)
        stock = (base.data.mocap_pos.copy(), base.data.mocap_quat.copy(), base.data.ctrl.copy())
        base.data.mocap_pos[:], base.data.mocap_quat[:], base.data.ctrl[:] = before
        base._set_action(action)
        for a, b in zip((base.data.mocap_pos, base.data.mocap_quat, base.data.ctrl), stock):
            np.testing.assert_array_equal(a, b)
        assert not np.array_equal(stock[0], before[0]) or not action[:3].any()
        env.step(action)


@pytest.mark.parametrize(("task", "name"), [("push", "env-3"), ("slide", "env-2"), ("push", "p1")])
def test_fast_step_gives_the_stock_codes_trajectory(task: str, name: str) -> None:
    """With the blocked fingers' partial forward pass (and the cached action and observation
    code), an env's trajectory over several episodes is the stock code's bit for bit:
    observations, rewards, successes and the solver's warm start."""
    from gymnasium_robotics.envs.fetch import MujocoFetchEnv

    def trajectory(stock: bool) -> tuple[np.ndarray, np.ndarray]:
        env = gym.make(get_variant(task, name).gym_id)
        base = _raw(env)
        if stock:
            for method in ("_step_callback", "_set_action", "generate_mujoco_observations"):
                setattr(base, method, getattr(MujocoFetchEnv, method).__get__(base))
        env.reset(seed=5)
        env.action_space.seed(5)
        rows = []
        for _ in range(180):
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            rows.append(np.concatenate([obs["observation"], obs["achieved_goal"],
                                        [reward, info["is_success"]]]))
            if terminated or truncated:
                env.reset()
        return np.array(rows), base.data.qacc_warmstart.copy()

    (ours, ours_warm), (stock, stock_warm) = trajectory(False), trajectory(True)
    assert np.array_equal(ours, stock) and np.array_equal(ours_warm, stock_warm)
    assert np.ptp(stock[:, 3:6], axis=0).max() > 0.01  # the object moved: contacts were in it


def test_envs_list_shows_a_results_folders_transfer_matrix(tmp_path) -> None:
    """``envs list -r FOLDER`` adds each target's zero-shot success per primitive from the
    folder's transfer matrix (here the shipped one), and says when a folder has none."""
    import json
    from pathlib import Path

    from typer.testing import CliRunner

    from dmfbench.cli import app
    from dmfbench.experiments.transfer import read_used

    shipped = Path(__file__).parents[1] / "results" / "quick"
    used = read_used(shipped)
    assert used is not None
    table = used.table
    p1_env1 = table[(table.task == "push") & (table.primitive == "p1") & (table.env == "env-1")]
    runner = CliRunner()
    result = runner.invoke(app, ["envs", "list", "-t", "push", "-r", str(shipped), "--json"])
    assert result.exit_code == 0, result.output
    rows = {r["name"]: r for r in json.loads(result.output)}
    assert rows["env-1"]["zero_shot"]["p1"] == pytest.approx(p1_env1.success_rate.mean())
    assert rows["p1"]["zero_shot"] == {}
    text = runner.invoke(app, ["envs", "list", "-t", "push", "-r", str(shipped)]).output
    mean = f"{p1_env1.success_rate.mean():.2f}"
    assert any(line.startswith("push/env-1") and mean in line for line in text.splitlines())
    empty = runner.invoke(app, ["envs", "list", "-t", "push", "-r", str(tmp_path)])
    assert empty.exit_code == 0 and "no transfer matrix" in empty.output


def test_envs_list_prints_every_variant_name_whole_in_80_columns() -> None:
    """A name is what the other commands take: folded over two lines it cannot be copied."""
    from typer.testing import CliRunner

    from dmfbench.cli import app
    from dmfbench.envs import list_variants

    text = CliRunner().invoke(app, ["envs", "list"], terminal_width=80).output
    names = {line.split()[0] for line in text.splitlines() if "/" in line.split(" ")[0]}
    assert names >= {f"{v.task}/{v.name}" for v in list_variants()}
    assert max(len(line) for line in text.splitlines()) <= 80


def test_cells_sort_in_the_suites_order() -> None:
    """Figures and the transfer matrix list cells as the suite does (the shift set by kind),
    not by name; a cell the registry lacks (a user's variant of another results folder) last."""
    from dmfbench.envs import suite_order

    cells = [("slide", "env-1"), ("push", "shift-cube"), ("push", "zz-mine"),
             ("push", "shift-ice"), ("push", "env-2")]
    push = [v.name for v in list_variants("push")]
    assert sorted(cells, key=lambda c: suite_order(*c)) == [
        ("push", "env-2"), ("push", "shift-ice"), ("push", "shift-cube"), ("push", "zz-mine"),
        ("slide", "env-1")]
    assert push.index("shift-stock") < push.index("shift-lemon")  # kind (a) before kind (b)
