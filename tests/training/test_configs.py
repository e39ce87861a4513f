"""Hydra configs: every preset composes, strategies resolve, bad values stop the run."""

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

import ucmar.run  # noqa: F401  (registers the base_config schema)
from ucmar.config import ConfigError, to_dataclass, validate
from ucmar.strategies import STRATEGIES

CONF = Path(ucmar.run.__file__).parent / "conf"


def compose_cfg(overrides=(), return_hydra_config=False):
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose("config", overrides=list(overrides),
                       return_hydra_config=return_hydra_config)


def test_default_config_is_ucmar_on_random_with_8_agents():
    cfg = validate(to_dataclass(compose_cfg(["run_dir=."])))
    assert (cfg.comm.name, cfg.env.family, cfg.env.num_agents) == ("ucmar", "random", 8)


@pytest.mark.parametrize("preset", sorted(p.stem for p in (CONF / "experiment").glob("*.yaml")))
def test_every_experiment_preset_composes(preset):
    cfg = validate(to_dataclass(compose_cfg([f"+experiment={preset}", "run_dir=."])))
    comm, family = preset.rsplit("_", 1)
    assert (cfg.comm.name, cfg.env.family) == (comm, family)


def test_every_comm_config_names_a_registered_strategy():
    names = {p.stem for p in (CONF / "comm").glob("*.yaml")}
    assert names == set(STRATEGIES)
    for name in names:
        assert to_dataclass(compose_cfg([f"comm={name}", "run_dir=."])).comm.name == name


@pytest.mark.parametrize("sweep", ["strategies", "random_rates", "prior_methods"])
def test_sweeps_compose(sweep):
    cfg = compose_cfg([f"+sweep={sweep}", "run_dir=."], return_hydra_config=True)
    assert "comm" in cfg.hydra.sweeper.params


@pytest.mark.parametrize("launcher, target", [
    ("local", "hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher"),
    ("slurm", "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher"),
])
def test_launchers_compose(launcher, target):
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher" if launcher == "slurm"
                        else "hydra_plugins.hydra_joblib_launcher")
    cfg = compose_cfg([f"hydra/launcher={launcher}", "run_dir=."], return_hydra_config=True)
    assert cfg.hydra.launcher._target_ == target


@pytest.mark.parametrize("override, message", [
    ("comm.selector.radius=-1", "comm.selector.radius=-1"),
    ("comm.selector.top_k=0", "comm.selector.top_k=0"),
    ("comm.tau_g=1.5", "comm.tau_g=1.5"),
    ("comm.gate_p=-0.1", "comm.gate_p=-0.1"),
    ("algo.total_frames=0", "algo.total_frames=0"),
    ("env.family=forest", "'forest'.*one of \\['file', 'mazes', 'random', 'warehouse'\\]"),
    ("comm.name=ucmr", "'ucmr'.*one of"),
    ("env.collision_system=bounce", "bounce.*priority"),
    ("logger.backend=mlflow", "mlflow.*csv"),
])
def test_bad_values_are_refused_with_the_value_and_the_choices(override, message):
    cfg = to_dataclass(compose_cfg([override, "run_dir=."]))
    with pytest.raises(ConfigError, match=message):
        validate(cfg)


def test_unknown_key_is_refused():
    with pytest.raises(ConfigError, match="radious"):
        to_dataclass({"comm": {"selector": {"radious": 3}}})


def test_group_files_mirror_the_dataclass_defaults():
    """conf/algo/mappo.yaml, conf/model/default.yaml, conf/logger/csv.yaml and the eval block
    restate the schema's defaults: a default lives in one place, stated twice."""
    from dataclasses import asdict

    from ucmar.config import ExperimentConfig

    composed = to_dataclass(compose_cfg(["run_dir=."]))
    schema = ExperimentConfig()
    for section in ("algo", "model", "logger", "eval"):
        assert asdict(getattr(composed, section)) == asdict(getattr(schema, section)), section
