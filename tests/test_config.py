import dataclasses

import pytest

from corerl_jax import config as config_lib
from corerl_jax.config import ConfigError


def _base():
    return {"sweep": {"seeds": 2, "lams": [0, 4], "episodes": 3}, "ddpg": {"hidden": [8, 8]}}


def test_shipped_configs_load_and_paper_settings_hold():
    paper = config_lib.load("configs/cartpole_ddpg.yaml")
    assert paper.ddpg.hidden == (400, 300) and paper.sweep.episodes == 1500
    assert paper.sweep.seeds == 6 and paper.sweep.lams == (0, 1, 2, 4, 8, 16)
    assert paper.sweep.adaptive and paper.mixing.lam_max == 15 and paper.mixing.lam_c == 0.3
    assert paper.learner.mixing == paper.mixing  # the learner's struct holds the section
    assert paper.ddpg.actor_lr == 1e-4 and paper.ddpg.critic_lr == 1e-3 and paper.ddpg.tau == 1e-3
    cpu = config_lib.load("configs/cartpole_ddpg_cpu.yaml")
    assert cpu.sweep.seeds >= 6 and set(cpu.sweep.lams) >= {0, 1, 2, 4, 8, 16}
    config_lib.load("tests/configs/tiny.yaml")


@pytest.mark.parametrize(
    ("patch", "message"),
    [
        ({"sweep": {"seedz": 3}}, r"unknown key\(s\) \['seedz'\] in sweep"),
        ({"learner": {}}, r"unknown key\(s\) \['learner'\] in top level"),
        ({"sweep": {"lams": [0, -1]}}, r"sweep.lams\[1\]: expected a value >= 0"),
        ({"sweep": {"lams": [0, float("nan")]}}, r"sweep.lams\[1\]: expected a finite number"),
        ({"sweep": {"lams": [1, 1]}}, r"sweep.lams: values must be distinct"),
        ({"sweep": {"episodes": 0}}, r"sweep.episodes: expected a value > 0"),
        ({"sweep": {"seeds": 2.5}}, r"sweep.seeds: expected an integer"),
        ({"sweep": {"adaptive": "yes"}}, r"sweep.adaptive: expected true or false"),
        ({"ddpg": {"gamma": 1.5}}, r"ddpg.gamma: expected a value in \[0, 1\]"),
        ({"mixing": {"lam_max": -1}}, r"mixing.lam_max: expected a value >= 0, got -1.0"),
        ({"mixing": {"lam_schedule": "mean"}}, r"mixing.lam_schedule: expected one of"),
        ({"mixing": {"lam": 2}}, r"mixing.lam: set by the sweep's variants; write sweep.lams"),
        ({"mixing": {"lam_cap": 2}}, r"unknown key\(s\) \['lam_cap'\] in mixing"),
        ({"ddpg": {"mixing": {}}}, r"ddpg.mixing: the mixing section is shared"),
        ({"ppo": {"n_envs": 0}}, r"ppo.n_envs: expected a value > 0"),
        ({"trpo": {"backtrack_coef": 1.0}}, r"trpo.backtrack_coef: expected a value in \(0, 1\)"),
        ({"sweep": {"keep_checkpoints": 0}}, r"sweep.keep_checkpoints: expected a value > 0"),
        ({"ddpg": {"hidden": [8]}}, r"ddpg.hidden: expected two positive integers"),
        ({"ddpg": {"actor_lr": "fast"}}, r"ddpg.actor_lr: expected a number"),
        ({"ddpg": {"batch_size": 64, "buffer_size": 10}}, r"ddpg.batch_size \(64\) must not"),
        ({"ddpg": {"train_on": "mixed"}}, r"ddpg.train_on: expected one of"),
        ({"prior": {"kind": "mpc"}},
         r"prior.kind: expected one of \['hinf', 'lqr'\] for env 'cartpole'"),
        ({"algo": "a2c"}, r"algo: expected one of \['ddpg', 'td3', 'sac', 'ppo', 'trpo'\]"),
        ({"sweep": {"lams": [], "adaptive": False}}, r"no variant to run"),
    ],
)
def test_bad_values_name_the_field(patch, message):
    data = _base()
    for section, values in patch.items():
        if isinstance(values, dict):
            data.setdefault(section, {}).update(values)
        else:
            data[section] = values
    with pytest.raises(ConfigError, match=message):
        config_lib.from_dict(data)


@pytest.mark.parametrize("name", ["lam_max", "lam_c", "lam_warmup", "warmup_episodes",
                                  "lam_floor", "lam_floor_episodes", "lam_schedule"])
@pytest.mark.parametrize("algo", ["ddpg", "ppo", "trpo"])
def test_an_old_mixing_key_names_its_new_place(algo, name):
    with pytest.raises(ConfigError) as e:
        config_lib.from_dict({"algo": algo, algo: {name: 1}})
    assert str(e.value) == f"{algo}.{name}: moved; write mixing.{name} instead"


def test_the_active_learner_gets_the_mixing_section_and_is_checked_with_it():
    cfg = config_lib.from_dict({"algo": "ppo", "sweep": {"episodes": 40, "chunk_episodes": 40},
                                "mixing": {"lam_max": 7.0}})
    assert cfg.learner.mixing.lam_max == 7.0 and cfg.ppo.mixing == cfg.mixing
    assert cfg.ddpg.mixing == config_lib.Mixing()  # an inactive section keeps the defaults
    # episode_mean is DDPG's only: the ppo struct refuses it, naming the mixing field
    with pytest.raises(ConfigError, match=r"mixing.lam_schedule: expected 'per_step' with ppo"):
        config_lib.from_dict({"algo": "ppo", "mixing": {"lam_schedule": "episode_mean"}})
    config_lib.from_dict({"algo": "ddpg", "mixing": {"lam_schedule": "episode_mean"}})


def test_a_struct_is_the_section_the_static_sizes_and_the_traced_leaves():
    import jax

    from corerl_jax.learners import CONFIGS

    for algo, cls in CONFIGS.items():
        c = cls.create()
        leaves = jax.tree.leaves(c)
        names = [f for f in config_lib.section_dict(c) if f in c.__dataclass_fields__]
        assert cls.create(**config_lib.section_dict(c)) == c  # a section round-trips
        # the leaves: the traced fields and the mixing section's (lam_schedule is static)
        traced = [n for n in names if c.__dataclass_fields__[n].metadata.get(
            "pytree_node", True)]
        assert len(leaves) == len(traced) + len(config_lib.Mixing.traced_names()), algo
        assert "hidden" not in traced and "lr" not in config_lib.Mixing.traced_names()


def test_yaml_scientific_notation_and_roundtrip(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("ddpg:\n  actor_lr: 1e-4\n  hidden: [8, 8]\n")
    cfg = config_lib.load(p)
    assert cfg.ddpg.actor_lr == 1e-4
    assert config_lib.from_dict(config_lib.to_dict(cfg)) == cfg
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.ddpg.actor_lr = 1.0  # frozen: nothing mutates a loaded config


def test_missing_file_and_bad_yaml(tmp_path):
    with pytest.raises(ConfigError, match="config file not found"):
        config_lib.load(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("sweep: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        config_lib.load(bad)
