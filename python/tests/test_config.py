"""ites.Config and ites.Task: presets, set/get by field name, validation errors, round trips."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

import ites


def test_presets_and_algos_are_listed():
    assert "tiny" in ites.presets() and "safety-gym-small" in ites.presets()
    names = [a for a, _ in ites.algos()]
    assert names[0] == "ites" and "td3-lag" in names
    assert ites.default_preset("PointGoal1") == "safety-gym-small"
    assert ites.default_steps_for("small") == 25_000


def test_preset_from_env_name_or_task():
    by_name = ites.Config.preset("small", "hrac", "HazardReach")
    task = ites.Task.from_env("HazardReach")
    by_task = ites.Config.preset("small", "hrac", task)
    assert by_name == by_task
    assert by_name.algo == "hrac"
    assert by_name.task == task
    assert task.obs_dim == 4 and task.goal_dim == 2 and task.action_dim == 2
    assert by_name.memory_bytes > 0


def test_custom_task():
    t = ites.Task(
        obs_dim=6,
        goal_dim=2,
        action_dim=2,
        action_scale=[1.0, 1.0],
        goal_in_obs=[0, 1],
        subgoal_scale=[2.0, 2.0],
        episode_len=50,
        cost_limit=5.0,
    )
    c = ites.Config.preset("tiny", "ites", t)
    assert c.task.obs_dim == 6 and c.get("task.episode_len") == 50
    assert "Task(obs_dim=6" in repr(t)


def test_set_chains_and_get_reads_back():
    c = ites.Config.preset("small", "ites", "HazardReach")
    same = c.set("controller.beta_imagination", 0.25).set("manager.td3.buffer_capacity", 300)
    assert same is c
    assert c.get("controller.beta_imagination") == 0.25
    assert c.get("manager.td3.buffer_capacity") == 300
    c.set("controller.td3.buffer_capacity", " 4000 ")  # strings as the CLI's --set
    assert c.get("controller.td3.buffer_capacity") == 4000
    c.set("controller.td3.batch", np.int64(32))  # numpy scalars
    assert c.get("controller.td3.batch") == 32
    # Learning rates are kept at single precision, as the presets and the C ABI hold them.
    c.set("controller.td3.actor_lr", 1e-4)
    assert c.get("controller.td3.actor_lr") == float(np.float32(1e-4))
    assert c.get("task.action_scale") == [1.0, 1.0]
    assert isinstance(c.get("controller.td3.hidden"), list)
    assert set(ites.Config.settable()) >= {"controller.beta_imagination", "schedule.eval_every_steps"}


def test_validation_errors_name_the_field_and_change_nothing():
    c = ites.Config.preset("small", "ites", "HazardReach")
    before = c.to_text()
    with pytest.raises(ites.ConfigError) as e:
        c.set("manager.td3.buffer_capacity", 0)
    assert e.value.field == "manager.td3.buffer_capacity"
    assert "manager.td3.buffer_capacity" in str(e.value)
    assert isinstance(e.value, ValueError) and isinstance(e.value, ites.Error)
    with pytest.raises(ites.ConfigError) as e:
        c.set("controller.beta_imagination", float("nan"))
    assert e.value.field == "controller.beta_imagination"
    with pytest.raises(ites.ConfigError) as e:
        c.set("controller.td3.buffer_capacity", -3)
    assert e.value.field == "controller.td3.buffer_capacity"
    with pytest.raises(ites.ConfigError) as e:
        c.set("controller.td3.buffer_capacity", 1000.5)
    assert e.value.field == "controller.td3.buffer_capacity"
    with pytest.raises(ites.ConfigError) as e:
        c.set("manager.td3.buffer_size", 10)
    assert e.value.field == "set" and "manager.td3.buffer_size" in str(e.value)
    with pytest.raises(TypeError):
        c.set("controller.beta_imagination", True)
    with pytest.raises(TypeError):
        c.set("controller.beta_imagination", [0.1])
    assert c.to_text() == before


def test_unknown_names():
    with pytest.raises(ValueError, match="unknown preset"):
        ites.Config.preset("huge", "ites", "HazardReach")
    with pytest.raises(ValueError, match="unknown algorithm"):
        ites.Config.preset("tiny", "sac", "HazardReach")
    with pytest.raises(ites.EnvError, match="unknown environment"):
        ites.Config.preset("tiny", "ites", "NoSuchEnv")
    with pytest.raises(TypeError):
        ites.Config.preset("tiny", "ites", 3)
    with pytest.raises(KeyError):
        ites.Config.preset("tiny", "ites", "HazardReach").get("no.such.field")


def test_text_dict_pickle_copy_round_trips():
    c = ites.Config.preset("small", "ites-no-qch", "PointGoal1").set("pid.kp", 0.5)
    assert ites.Config.from_text(c.to_text()) == c
    assert pickle.loads(pickle.dumps(c)) == c
    d = copy.deepcopy(c)
    assert d == c and d is not c
    d.set("pid.kp", 0.25)
    assert d != c
    assert hash(c) == c.text_hash
    as_dict = c.to_dict()
    assert as_dict["algo"] == "ites-no-qch" and as_dict["pid.kp"] == 0.5
    assert list(as_dict)[:2] == ["algo", "task.obs_dim"]
    with pytest.raises(ites.ConfigError):
        ites.Config.from_text(c.to_text().replace("pid.kp = 0.5", "pid.kp = -1"))


def test_for_env_is_the_cli_configuration():
    c = ites.Config.for_env("HazardReach", "ites", steps=6000)
    # `ites train` scales the preset's schedule to the step budget.
    want = ites.Config.preset("small", "ites", "HazardReach").scale_schedule_to(6000)
    assert c == want
    ref = ites.Config.for_env("HazardReach", "ites", reference_schedule=True)
    assert ref == ites.Config.preset("small", "ites", "HazardReach")
