"""ites.make / ites.make_safe: gymnasium's environment checker, seeding, the 6-tuple variant."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import (
    check_env,
    check_reset_options,
    check_reset_return_type,
    check_reset_seed_determinism,
)

import ites
from ites.gym import SafeToGymnasium

ALL = [e["name"] for e in ites.envs()]

# The checker's advice about unbounded observation boxes and unnormalised action bounds.
ADVICE = ("infinity", "symmetric and normalized", "alternative render modes")


def _check(env) -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    other = [str(w.message) for w in caught if not any(a in str(w.message) for a in ADVICE)]
    assert not other, other


def test_the_registry_is_listed():
    assert len(ALL) == 9 and "PointGoal1" in ALL and "HazardReach" in ALL
    e = next(e for e in ites.envs() if e["name"] == "HazardReach")
    assert e["obs_dim"] == 4 and e["family"] == "hazard-reach" and e["max_episode_steps"] == 80


@pytest.mark.parametrize("name", ALL)
def test_every_environment_passes_the_checker(name):
    _check(ites.make(name))


@pytest.mark.parametrize("kwargs", [{"goal_obs": False}, {"mode": "eval"}, {"render_mode": "rgb_array"}])
def test_variants_pass_the_checker(kwargs):
    _check(ites.make("PointGoal1", **kwargs))


@pytest.mark.parametrize("name", ["HazardReach", "SafeAntMazeC", "CarGoal1"])
def test_the_safety_gymnasium_variant(name):
    env = ites.make_safe(name)
    # The checks that do not step apply as they are; the step checks through the adapter.
    check_reset_return_type(env)
    check_reset_seed_determinism(env)
    check_reset_options(env)
    _check(SafeToGymnasium(ites.make_safe(name)))
    obs, info = env.reset(seed=4)
    assert obs in env.observation_space
    out = env.step(env.action_space.sample())
    assert len(out) == 6
    obs, reward, cost, terminated, truncated, info = out
    assert isinstance(reward, float) and isinstance(cost, float)
    assert cost == info["cost"] and cost >= 0.0
    assert isinstance(terminated, bool) and isinstance(truncated, bool)
    # The same trajectory as the 5-tuple environment.
    plain = ites.make(name)
    plain.reset(seed=4)
    env.reset(seed=4)
    for a in [plain.action_space.sample() for _ in range(20)]:
        o1, r1, t1, u1, i1 = plain.step(a)
        o2, r2, c2, t2, u2, i2 = env.step(a)
        assert np.array_equal(o1["observation"], o2["observation"])
        assert (r1, i1["cost"], t1, u1) == (r2, c2, t2, u2)


def test_seeded_resets_are_deterministic_and_continue_the_stream():
    env = ites.make("PointGoal1")
    firsts = [env.reset(seed=11)[0]["desired_goal"] for _ in range(2)]
    assert np.array_equal(*firsts)
    env.reset(seed=11)
    a = [env.reset()[0]["desired_goal"] for _ in range(3)]
    env.reset(seed=11)
    b = [env.reset()[0]["desired_goal"] for _ in range(3)]
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=False))
    assert not np.array_equal(a[0], a[1])
    other = ites.make("PointGoal1")
    assert not np.array_equal(other.reset(seed=12)[0]["desired_goal"], firsts[0])
    # Unseeded environments differ from one another (gymnasium's entropy seeding).
    g1 = ites.make("PointGoal1").reset()[0]["desired_goal"]
    g2 = ites.make("PointGoal1").reset()[0]["desired_goal"]
    assert not np.array_equal(g1, g2)


def test_eval_mode_cycles_through_the_tasks():
    env = ites.make("SafeAntMazeW", mode="eval")
    n = env.env_spec["eval_tasks"]
    assert n > 1
    goals = [env.reset(seed=0)[0]["desired_goal"]] + [env.reset()[0]["desired_goal"] for _ in range(n)]
    assert np.array_equal(goals[0], goals[n])
    assert np.array_equal(env.reset(options={"task": 1})[0]["desired_goal"], goals[1])


def test_steps_info_and_errors():
    env = ites.make("HazardReach", goal_obs=False)
    with pytest.raises(ites.EnvError, match="reset"):
        env.step(np.zeros(2, np.float32))
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs.shape == (4,)
    assert info["desired_goal"].shape == (2,)
    obs, reward, terminated, truncated, info = env.step([0.1, 0.2])  # any array-like action
    assert set(info) >= {"cost", "goal_met", "success", "action_clipped", "achieved_goal", "desired_goal"}
    assert not info["action_clipped"]
    assert env.step(np.array([5.0, 0.0]))[4]["action_clipped"]
    with pytest.raises(ites.EnvError, match="length"):
        env.step(np.zeros(3, np.float32))
    with pytest.raises(ites.EnvError, match="finite"):
        env.step(np.array([np.nan, 0.0], np.float32))
    with pytest.raises(ites.EnvError, match="unknown environment"):
        ites.make("NoSuchEnv")
    steps = 2
    while not (terminated or truncated):
        *_, terminated, truncated, _ = env.step(env.action_space.sample())
        steps += 1
    assert truncated and steps == env.max_episode_steps


def test_gymnasium_make_and_render():
    env = gymnasium.make("ites/HazardReach-v0", render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    assert ites.make("hazardreach").name == "HazardReach"  # any case, as the CLI


def test_native_env_reads_into_callers_arrays():
    env = ites.make("HazardReach")
    env.reset(seed=3)
    n = env.native
    buf = np.zeros(4, np.float32)
    assert n.observation(out=buf) is buf
    assert np.array_equal(buf, n.observation())
    with pytest.raises(TypeError, match="float32"):
        n.step(np.zeros(2, np.float64))
