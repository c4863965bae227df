"""The config tree (``jaxgen.config``): one override syntax, a dict form that round-trips, the
study's presets, and ``--set`` / ``--config`` / ``--preset`` on the command line."""

import dataclasses
import json
from pathlib import Path

import pytest

from jaxgen import config as tree
from jaxgen.cli import build_parser
from jaxgen.cli._common import UsageError
from jaxgen.cli.study import _reproduce_config
from jaxgen.dqn import DQNConfig
from jaxgen.experiments import PRESETS, EnvConfig, ReproduceConfig, preset, quick_config
from jaxgen.ga import GAConfig

ROOT = Path(__file__).resolve().parents[1]


def test_override_parses_each_field_type_and_validates_like_the_constructor():
    base = ReproduceConfig()
    c = tree.override(base, [
        "dqn.lr=3e-4", "ga.population_size=32", "env.knowledge=shared", "seeds=0,1,2",
        "dqn.hidden=64,32", "dqn.mask_actions=false", "only=greedy,ga", "only=none",
        "variant_dqn.train_every=2", "paper_dqn=none", "train_env_steps=1_000_000",
    ])  # fmt: skip
    assert c.dqn.lr == 3e-4 and isinstance(c.dqn.lr, float)
    assert c.ga.population_size == 32 and c.env.knowledge == "shared"
    assert c.seeds == (0, 1, 2) and c.dqn.hidden == (64, 32) and c.dqn.mask_actions is False
    assert c.only is None and c.paper_dqn == () and c.train_env_steps == 1_000_000
    assert dict(c.variant_dqn) == {**dict(base.variant_dqn), "train_every": 2}
    # everything not named is the base's
    assert dataclasses.replace(c, dqn=base.dqn, ga=base.ga, env=base.env, seeds=base.seeds,
                               variant_dqn=base.variant_dqn, paper_dqn=base.paper_dqn,
                               train_env_steps=base.train_env_steps) == base  # fmt: skip
    assert tree.override(base, []) is base


@pytest.mark.parametrize(
    "item, message",
    [
        ("dqn.lrr=1", "dqn.lrr=1: 'lrr' is not a setting of DQNConfig (settings: num_envs,"),
        ("ga=3", "'ga' is a group of settings: set ga.<setting>"),
        ("num_maps.x=3", "'num_maps' is a setting, not a group"),
        ("env.height=ten", "takes an integer, got 'ten'"),
        ("dqn.gamma=fast", "takes a number, got 'fast'"),
        ("dqn.double=yes", "takes true or false, got 'yes'"),
        ("seeds=-1", "seeds must be distinct integers >= 0, got (-1,)"),
        ("dqn.lr=-1", "lr"),
        ("env.knowledge=psychic", "knowledge must be 'private' or 'shared', got 'psychic'"),
        ("variant_dqn.bias=1", "'bias' is not a DQNConfig field"),
        ("variant_dqn=1", "a mapping is set entry by entry"),
        ("nonsense", "an override is PATH=VALUE"),
    ],
)
def test_a_bad_override_names_the_item_and_what_is_allowed(item, message):
    with pytest.raises(ValueError) as err:
        tree.override(ReproduceConfig(), [item])
    assert message in str(err.value)


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_every_preset_round_trips_through_json(name):
    config = preset(name)
    data = json.loads(json.dumps(config.to_dict()))
    assert ReproduceConfig.from_dict(data) == config
    assert tree.from_dict(GAConfig, tree.to_dict(config.ga)) == config.ga
    assert DQNConfig.from_dict(data["dqn"]) == config.dqn
    assert "dqn.lr" in tree.settings(config) and "env.height" in tree.settings(config)


def test_presets_are_the_full_quick_and_tiny_studies():
    assert preset("full") == ReproduceConfig() and preset("quick") == quick_config()
    tiny = preset("tiny")
    assert tiny.num_agents == (1,) and tiny.num_maps == 8 and tiny.dqn.num_envs == 8
    with pytest.raises(ValueError, match="preset must be one of 'full', 'quick', 'tiny'"):
        preset("huge")


def test_a_results_file_from_before_the_env_node_still_loads():
    doc = json.loads((ROOT / "bench/results/reproduce_full/results.json").read_text())
    assert ReproduceConfig.from_dict(doc["meta"]["config"]) == ReproduceConfig()  # the full run
    # Files written before the env node (e.g. the full run at d1027c3) held its fields at the top
    # (the five it had then; the movers' fields came later, inside the node).
    flat = {k: v for k, v in doc["meta"]["config"].items() if k != "env"}
    legacy = ("family", "height", "width", "density", "knowledge")
    flat.update({k: doc["meta"]["config"]["env"][k] for k in legacy})
    assert "height" in flat and "env" not in flat
    config = ReproduceConfig.from_dict(flat)
    assert config.env == EnvConfig(flat["family"], flat["height"], flat["width"],
                                   flat["density"], flat["knowledge"])  # fmt: skip
    assert config.seeds == tuple(flat["seeds"]) and config.num_maps == flat["num_maps"]
    with pytest.raises(ValueError, match="'colour': not a ReproduceConfig field"):
        ReproduceConfig.from_dict({**flat, "colour": "red"})


def _cli_config(*argv):
    return _reproduce_config(build_parser().parse_args(["reproduce", *argv]))


def test_reproduce_options_presets_set_and_config_build_one_config(tmp_path):
    assert _cli_config() == ReproduceConfig()
    assert _cli_config("--quick") == _cli_config("--preset", "quick") == quick_config()
    # the named options are shorthands for nodes of the same tree
    tiny_by_flags = _cli_config(
        "--agents", "1", "--maps", "8", "--seeds", "0", "1", "--train-steps", "18000",
        "--ga-population", "4", "--ga-generations", "1", "--ga-maps", "2", "--num-envs", "8",
    )  # fmt: skip
    assert tiny_by_flags == preset("tiny")
    assert _cli_config("--preset", "tiny", "--set", "dqn.lr=3e-4").dqn.lr == 3e-4
    assert _cli_config("--knowledge", "shared").env.knowledge == "shared"
    # --config reruns a results file's config; --set and the named options apply on top of it
    changed = tree.override(preset("tiny"), ["ga.generations=2", "env.density=0.3"])
    path = tmp_path / "results.json"
    path.write_text(json.dumps({"meta": {"config": changed.to_dict()}}))
    assert _cli_config("--config", str(path)) == changed
    assert _cli_config("--config", str(path), "--maps", "4").num_maps == 4
    assert _cli_config("--config", str(path), "--set", "seeds=3").seeds == (3,)
    (tmp_path / "empty.json").write_text("{}")
    with pytest.raises(UsageError, match="records no config"):
        _cli_config("--config", str(tmp_path / "empty.json"))
    with pytest.raises(UsageError, match="excludes --preset"):
        _cli_config("--config", str(path), "--quick")
