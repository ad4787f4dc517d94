"""Profiles and ``--set`` overrides."""

from __future__ import annotations

import pytest

from dmfbench.config import PROFILES, apply_overrides, config_from_dict, get_profile


def test_profiles_checkpoints_and_budgets() -> None:
    for name, config in PROFILES.items():
        assert config.checkpoints == (50, 100, 150, 200), name
        # Every checkpoint falls on a whole training cycle.
        cycle = config.episodes_per_cycle * 50
        assert all(steps % cycle == 0 for steps in config.checkpoint_steps()), name
    assert get_profile("paper").checkpoint_steps()[-1] == 1_000_000
    assert get_profile("paper").net_arch == (256, 256, 256)


def test_overrides_are_typed() -> None:
    config = apply_overrides(get_profile("smoke"), ["net_arch=32,16", "clip_return=false",
                                                    "gamma=0.9", "algo=sac"])
    assert config.net_arch == (32, 16) and config.clip_return is False
    assert config.gamma == 0.9 and config.algo == "sac"
    assert config_from_dict(config.to_dict()) == config
    assert config.digest() != get_profile("smoke").digest()


@pytest.mark.parametrize(("item", "message"), [
    ("gama=0.9", "unknown key"), ("gamma=high", "expected float"), ("gamma=2", "gamma"),
    ("algo=ppo", "valid: ddpg, td3, sac"), ("batch_size=0", "must be > 0"),
    ("clip_return=maybe", "true or false"), ("random_eps=1.5", "[0, 1]"), ("novalue", "key=value"),
])
def test_bad_overrides(item: str, message: str) -> None:
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        apply_overrides(get_profile("smoke"), [item])


def test_config_file(tmp_path) -> None:
    from typer.testing import CliRunner

    from dmfbench.cli import app
    from dmfbench.config import read_config_file

    path = tmp_path / "cfg.toml"
    path.write_text('net_arch = [32, 16]\nclip_return = false\ngamma = 0.9\n')
    items = read_config_file(path)
    config = apply_overrides(get_profile("smoke"), [f"{k}={v}" for k, v in items.items()])
    assert config.net_arch == (32, 16) and config.clip_return is False and config.gamma == 0.9
    path.write_text('gama = 0.9\n')
    result = CliRunner().invoke(app, ["run", "--method", "ddpg-her", "--config", str(path),
                                      "--out", str(tmp_path / "r")])
    assert result.exit_code == 2 and "unknown key 'gama'" in result.output
    assert not (tmp_path / "r").exists()


def test_run_identity_follows_what_the_method_uses() -> None:
    from dmfbench.runs import make_spec

    def run_id(method: str, overrides: tuple[str, ...] = (), names: list[str] | None = None) -> str:
        return make_spec(method, "push", "env-1", 0, "quick", list(overrides), names).run_id

    # A scratch run never reads primitive, TL or DMF options: changing them keeps its folder.
    assert run_id("ddpg-her") == run_id("ddpg-her", ("primitive_reward=sparse",
                                                     "dmf_critic_init=primitive", "tl_source=p2"))
    # ... but every option it does read moves it to a new folder.
    assert run_id("ddpg-her") != run_id("ddpg-her", ("noise_std=0.1",))
    # DMF reads its own options and the primitives' reward, not TL's source.
    assert run_id("dmf2-mgr") != run_id("dmf2-mgr", ("dmf_critic_init=primitive",))
    assert run_id("dmf2-mgr") != run_id("dmf2-mgr", ("primitive_reward=sparse",))
    assert run_id("dmf2-mgr") == run_id("dmf2-mgr", ("tl_source=p2",))
    assert run_id("tl") != run_id("tl", ("tl_source=p2",))
    # Naming the default primitives is the same run; other primitives are another run.
    assert run_id("dmf2-mgr") == run_id("dmf2-mgr", names=["p1", "p2"])
    assert run_id("dmf2-mgr") != run_id("dmf2-mgr", names=["p2", "p3"])
    assert run_id("tl") != run_id("tl", names=["p3"])
