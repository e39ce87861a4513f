"""Hydra configs: every preset composes, strategies resolve, bad values stop the run."""

import subprocess
import sys
from dataclasses import asdict, replace
from pathlib import Path

import pytest
import yaml
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

import ucmar.run  # noqa: F401  (registers the base_config schema)
from ucmar.config import (
    CommConfig,
    ConfigError,
    ExperimentConfig,
    ModelConfig,
    comm_preset,
    env_preset,
    to_dataclass,
    validate,
)
from ucmar.strategies import STRATEGIES, build_policy

CONF = Path(ucmar.run.__file__).parent / "conf"


def compose_cfg(overrides=(), return_hydra_config=False):
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose("config", overrides=list(overrides),
                       return_hydra_config=return_hydra_config)


def test_default_config_is_ucmar_on_random_with_8_agents():
    cfg = validate(to_dataclass(compose_cfg(["run_dir=."])))
    assert (cfg.comm.name, cfg.env.family, cfg.env.num_agents) == ("ucmar", "random", 8)


# presets that set up a task (not a strategy x family pair): what each must hold
TASK_PRESETS = {
    **{f"learn_{fam}8": dict(comm="ucmar", family=fam, on_target="finish", max_steps=steps,
                             collision_system="priority", observation="guided")
       for fam, steps in (("random", 64), ("mazes", 128), ("warehouse", 64))},
    "pogema_benchmark_random": dict(comm="ucmar", family="benchmark_random", on_target="nothing",
                                    max_steps=128, collision_system="soft", observation="guided"),
    "learn_comm": dict(comm="ucmar", family="warehouse", on_target="finish", max_steps=64,
                       collision_system="priority", observation="guided"),
    "pogema_benchmark_mazes": dict(comm="ucmar", family="benchmark_mazes", on_target="nothing",
                                   max_steps=128, collision_system="soft", observation="guided"),
    "quickstart": dict(comm="ucmar", family="random", on_target="finish", max_steps=64,
                       collision_system="priority", observation="guided"),
}


def test_quickstart_is_the_default_env_cloned_from_the_planner():
    """The README's main job: the default env (the paper's), its policy cloned from 2000
    planner episodes with sender offsets from every agent in the radius, sampled at T=1.5."""
    default = to_dataclass(compose_cfg(["run_dir=."]))
    cfg = validate(to_dataclass(compose_cfg(["+experiment=quickstart", "run_dir=."])))
    assert replace(cfg.env, observation="pogema") == default.env
    assert (cfg.algo.total_frames, cfg.algo.imitation.episodes, cfg.algo.imitation.epochs) == \
        (0, 2000, 8)
    assert (cfg.comm.relative_position, cfg.comm.selector.top_k, cfg.eval.temperature) == \
        (5, None, 1.5)


@pytest.mark.parametrize("preset", sorted(p.stem for p in (CONF / "experiment").glob("*.yaml")))
def test_every_experiment_preset_composes(preset):
    cfg = validate(to_dataclass(compose_cfg([f"+experiment={preset}", "run_dir=."])))
    assert cfg.algo.precision == "auto"  # no preset assumes a CPU with native bf16
    if preset in TASK_PRESETS:
        want = TASK_PRESETS[preset]
        got = dict(comm=cfg.comm.name, family=cfg.env.family, on_target=cfg.env.on_target,
                   max_steps=cfg.env.max_steps, collision_system=cfg.env.collision_system,
                   observation=cfg.env.observation)
        assert got == want
        assert cfg.algo.rollout_steps >= cfg.env.max_steps  # whole episodes per rollout
        return
    comm, family = preset.rsplit("_", 1)
    assert (cfg.comm.name, cfg.env.family) == (comm, family)


def test_task_preset_takes_another_strategy():
    cfg = to_dataclass(compose_cfg(["+experiment=pogema_benchmark_random", "comm=none",
                                    "run_dir=."]))
    assert (cfg.comm.name, cfg.env.family, cfg.env.num_agents) == ("none", "benchmark_random", 32)


@pytest.mark.parametrize("comm", ["ucmar", "none", "always"])
def test_benchmark_preset_clones_the_planner_alone_with_sender_offsets(comm):
    """pogema_benchmark_random trains by behaviour cloning alone (1000 episodes at each count,
    8 epochs, no PPO), its messages carrying sender offsets from every agent within the radius."""
    cfg = validate(to_dataclass(compose_cfg(["+experiment=pogema_benchmark_random",
                                             f"comm={comm}", "run_dir=."])))
    imitation = cfg.algo.imitation
    assert (imitation.episodes, imitation.epochs, cfg.algo.total_frames) == (1000, 8, 0)
    assert (cfg.comm.name, cfg.comm.relative_position, cfg.comm.selector.top_k) == (comm, 5, None)
    # cloned from LaCAM on 32- and 64-agent demonstrations, no aggregation round (one round
    # at 64 agents is an override away)
    assert (imitation.expert, imitation.agents, imitation.rounds) == ("lacam", [32, 64], 0)
    assert imitation.round_agents == [64]


def test_the_mazes_preset_clones_lacam_on_mazes_with_the_random_presets_sets_beside():
    cfg = validate(to_dataclass(compose_cfg(["+experiment=pogema_benchmark_mazes", "run_dir=."])))
    imitation = cfg.algo.imitation
    assert (cfg.env.family, cfg.env.num_agents) == ("benchmark_mazes", 32)
    assert (imitation.expert, imitation.rounds, imitation.episodes) == ("lacam", 0, 500)
    assert imitation.agents is None  # 32 agents alone on Mazes, not the Random preset's counts
    # the Random preset's two sets beside them: its family, counts and episodes
    random = to_dataclass(compose_cfg(["+experiment=pogema_benchmark_random", "run_dir=."]))
    assert imitation.extra_sets == [
        {"family": random.env.family, "agents": n, "episodes": random.algo.imitation.episodes}
        for n in random.algo.imitation.agents]


@pytest.mark.parametrize("comm", sorted(p.stem for p in (CONF / "comm").glob("*.yaml")))
def test_learn_comm_is_learn_warehouse8_with_sender_offsets_for_every_strategy(comm):
    """learn_comm = learn_warehouse8 + comm.relative_position=5, and every strategy runs on
    it (the clip is moot for none)."""
    cfg = validate(to_dataclass(compose_cfg(["+experiment=learn_comm", f"comm={comm}",
                                             "run_dir=."])))
    base = validate(to_dataclass(compose_cfg(["+experiment=learn_warehouse8", f"comm={comm}",
                                              "comm.relative_position=5", "run_dir=."])))
    assert cfg.comm.relative_position == 5 and cfg == base


def test_every_comm_config_names_a_registered_strategy():
    names = {p.stem for p in (CONF / "comm").glob("*.yaml")}
    assert names == set(STRATEGIES)
    for name in names:
        assert to_dataclass(compose_cfg([f"comm={name}", "run_dir=."])).comm.name == name


@pytest.mark.parametrize("sweep, grid", [
    # the figures each sweep feeds (docs/reproduce.md): 4 strategies x 3 families x 3 seeds
    ("strategies", {"comm": "none,always,random,ucmar", "env": "random,mazes,warehouse",
                    "seed": "0,1,2"}),
    ("random_rates", {"comm": "random", "comm.gate_p": "0.25,0.5,0.75",
                      "env": "random,mazes,warehouse", "seed": "0,1,2"}),
    ("prior_methods", {"comm": "ucmar,ic3net,tarmac,none", "env": "random,mazes,warehouse",
                       "seed": "0,1,2"}),
])
def test_sweeps_compose_to_their_grid_of_valid_jobs(sweep, grid):
    cfg = compose_cfg([f"+sweep={sweep}", "run_dir=."], return_hydra_config=True)
    params = {k: str(v) for k, v in cfg.hydra.sweeper.params.items()}
    assert params == grid
    # every job of the grid composes and validates (one job per value of each axis)
    for key, values in grid.items():
        for value in values.split(","):
            job = to_dataclass(compose_cfg([f"{key}={value}", "run_dir=."]))
            validate(job)
            if key == "comm":
                assert job.comm == comm_preset(value)
            elif key == "env":
                # the preset, with reward.gamma=null filled from the job's algo.gamma
                assert job.env == to_dataclass(ExperimentConfig(env=env_preset(value),
                                                                algo=job.algo)).env
            elif key == "comm.gate_p":
                assert job.comm.gate_p == float(value)


def test_experiment_config_defaults_are_the_composed_default_config():
    """``ExperimentConfig()`` is what ``python -m ucmar.run`` runs without overrides (both
    through :func:`to_dataclass`, which fills an ``env.reward.gamma=null`` with ``algo.gamma``)."""
    composed = to_dataclass(compose_cfg(["run_dir=."]))
    assert asdict(composed) == asdict(to_dataclass(ExperimentConfig(run_dir=".")))
    assert (composed.env.reward.gamma, composed.algo.gamma) == (1.0, 0.99)
    # the drifted defaults of before, pinned: 12x12 maps, shaping 0.1, 16 conv channels
    assert (composed.env.size, composed.env.reward.shaping, composed.model.conv_channels) == (
        12, 0.1, 16)


@pytest.mark.parametrize("name", sorted(p.stem for p in (CONF / "comm").glob("*.yaml")))
def test_comm_preset_is_what_hydra_composes(name):
    assert to_dataclass(compose_cfg([f"comm={name}", "run_dir=."])).comm == comm_preset(name)
    # the preset's file is merged onto the defaults: what it writes wins, the rest is default
    written = yaml.safe_load((CONF / "comm" / f"{name}.yaml").read_text())
    preset = asdict(comm_preset(name))
    for key, value in written.items():
        assert preset[key] == ({**asdict(CommConfig())[key], **value} if isinstance(value, dict)
                               else value), key


@pytest.mark.parametrize("name", sorted(p.stem for p in (CONF / "env").glob("*.yaml")))
def test_env_preset_is_what_hydra_composes(name):
    composed = to_dataclass(compose_cfg([f"env={name}", "run_dir=."]))
    assert composed.env == to_dataclass(ExperimentConfig(env=env_preset(name))).env
    assert env_preset(name).family == name


def test_unknown_preset_names_the_presets():
    with pytest.raises(ConfigError, match=r"comm='bogus' has no preset; expected one of "
                                          r"\['always', 'ic3net'"):
        comm_preset("bogus")


def test_unknown_strategy_is_refused_where_policies_are_built():
    with pytest.raises(ConfigError, match=r"comm.name='ucmr' is not a registered strategy; "
                                          r"expected one of \['always'"):
        build_policy(CommConfig(name="ucmr"), ModelConfig(), 11)


def test_validation_imports_neither_torch_nor_the_registry_nor_the_envs():
    code = ("import sys; from ucmar.config import ExperimentConfig, validate; "
            "validate(ExperimentConfig()); "
            "print(sorted(m for m in ('torch', 'ucmar.strategies', 'ucmar.envs') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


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
    ("comm.tau_exec=-0.2", "comm.tau_exec=-0.2.*null or a number in \\[0, 1\\]"),
    ("comm.relative_position=0", "comm.relative_position=0.*integer >= 1"),
    ("comm.gate_p=-0.1", "comm.gate_p=-0.1"),
    ("algo.total_frames=0", "algo.total_frames=0"),
    ("env.family=forest", "'forest'.*one of \\['benchmark_mazes', 'benchmark_random', 'file', 'mazes', 'random', 'warehouse'\\]"),
    ("env.collision_system=bounce", "bounce.*priority"),
    ("logger.backend=mlflow", "mlflow.*csv"),
])
def test_bad_values_are_refused_with_the_value_and_the_choices(override, message):
    cfg = to_dataclass(compose_cfg([*override.split(), "run_dir=."]))
    with pytest.raises(ConfigError, match=message):
        validate(cfg)


@pytest.mark.parametrize("comm", ["ucmar", "always", "tarmac", "ic3net", "tarmac_rnn",
                                  "ic3net_rnn", "none"])
def test_relative_position_is_accepted_by_every_messenger(comm):
    """Every messenger that sends embeds the offsets; none accepts the clip as moot."""
    cfg = validate(to_dataclass(compose_cfg([f"comm={comm}", "comm.relative_position=3",
                                             "run_dir=."])))
    assert cfg.comm.relative_position == 3


def test_ucmar_kl_is_ucmar_with_the_kl_teacher_and_an_execution_threshold():
    """The preset changes the teacher's target and the execution threshold, nothing else."""
    kl = comm_preset("ucmar_kl")
    assert (kl.teacher.target, kl.tau_exec, kl.tau_g) == ("kl", 0.4, 0.5)
    assert replace(kl, name="ucmar", teacher=comm_preset("ucmar").teacher,
                   tau_exec=None) == comm_preset("ucmar")
    gate = build_policy(kl, ModelConfig(), 11).parts.gate
    assert (gate.threshold, gate.execution_threshold) == (0.5, 0.4)


def test_a_bool_or_a_float_where_an_integer_belongs_is_refused_in_code_too():
    """Hydra's schema refuses these on the command line; a config built in code reaches
    ``validate``, which refuses them by name (True is an int to Python)."""
    cfg = ExperimentConfig()
    cases = [
        (replace(cfg, comm=replace(cfg.comm, selector=replace(cfg.comm.selector, top_k=True))),
         r"comm.selector.top_k=True.*integer >= 1"),
        (replace(cfg, seed=True), r"seed=True.*integer >= 0"),
        (replace(cfg, algo=replace(cfg.algo, imitation=replace(cfg.algo.imitation, rounds=1.5))),
         r"algo.imitation.rounds=1.5.*integer >= 0"),
    ]
    for bad, message in cases:
        with pytest.raises(ConfigError, match=message):
            validate(bad)


def test_unknown_key_is_refused():
    with pytest.raises(ConfigError, match="radious"):
        to_dataclass({"comm": {"selector": {"radious": 3}}})


