"""Profiles and ``--set`` overrides."""

from __future__ import annotations

import pytest

from dmfbench.rl.config import PROFILES, apply_overrides, config_from_dict, get_profile


def test_profiles_checkpoints_and_budgets() -> None:
    for name, config in PROFILES.items():
        # Table I's checkpoints; slide's run six times as long, scored every 50k (100 units).
        expected = tuple(range(100, 1201, 100)) if name == "slide" else (50, 100, 150, 200)
        assert config.checkpoints == expected, name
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
    from dmfbench.rl.config import read_config_file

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
    from dmfbench.experiments.spec import make_spec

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


def test_every_field_declares_its_section_and_methods_read_sections() -> None:
    """Run identity follows from the sections: a scratch run ignores the primitives', TL's and
    DMF's options, TL ignores DMF's, DMF ignores TL's, and TD3/SAC ignore DDPG's extras (SAC
    also the Gaussian noise)."""
    import dataclasses

    from dmfbench.rl.config import SECTIONS, TrainConfig, fields_in, unread_fields
    from dmfbench.rl.methods import parse_method

    for f in dataclasses.fields(TrainConfig):
        assert f.metadata.get("section") in SECTIONS, f.name
    assert sorted(fields_in(*SECTIONS)) == sorted(f.name for f in dataclasses.fields(TrainConfig))
    dmf, tl, prim = set(fields_in("dmf")), set(fields_in("tl")), set(fields_in("primitives"))
    assert set(unread_fields(parse_method("ddpg-her"), "ddpg")) == dmf | tl | prim
    assert set(unread_fields(parse_method("tl-mgr"), "ddpg")) == dmf
    assert set(unread_fields(parse_method("dmf3"), "ddpg")) == tl
    extras = {"random_eps", "action_l2", "clip_return", "target_update", "critic_warmup"}
    assert set(unread_fields(parse_method("dmf3"), "td3")) == tl | extras
    sac = set(unread_fields(parse_method("ddpg-her"), "sac"))
    assert sac == dmf | tl | prim | extras | {"noise_std"}
    with pytest.raises(ValueError, match="unknown config sections"):
        fields_in("nope")


def test_options_an_algorithm_does_not_read_do_not_change_its_run() -> None:
    from dmfbench.experiments.spec import make_spec

    def run_id(*options: str) -> str:
        return make_spec("ddpg-her", "push", "env-1", 0, "smoke", list(options)).run_id

    assert run_id("algo=sac") == run_id("algo=sac", "action_l2=1", "noise_std=0.5")
    assert run_id("algo=td3") != run_id("algo=td3", "noise_std=0.5")
    assert run_id() != run_id("action_l2=1")


def test_run_identity_is_stable_across_code_versions() -> None:
    """The identity scheme names shipped and running results: it must not drift when the code
    is reorganised or options are added (these hashes are those of the ablation runs shipped
    in ``results/ablations/`` on 2026-12-15, trained before ``quick`` had the primitives'
    competence rule, which their records therefore lack)."""
    from dmfbench.experiments.spec import make_spec

    def digest(method: str, *options: str) -> str:
        return make_spec(method, "push", "env-1", 0, "quick",
                         ["checkpoints=10,25,50", "primitive_min_success=0",
                          "primitive_max_steps=0", *options]).run_id.rsplit("_", 1)[1]

    assert digest("ddpg-her-mgr") == "6a64917f"
    assert digest("tl-mgr") == "6058722d"
    assert digest("dmf3-mgr") == "6d438d14"
    assert digest("dmf3-mgr", "dmf_critic_init=primitive") == "287670b7"
