"""ites.Agent: the episode lifecycle, zero-copy arrays, bad inputs, the GIL, checkpoints."""

from __future__ import annotations

import pickle
import threading
import time

import numpy as np
import pytest

import ites
from conftest import run_episode


def _first_obs(seed: int = 0):
    env = ites.make("HazardReach")
    obs, _ = env.reset(seed=seed)
    return env, obs["observation"], obs["achieved_goal"], obs["desired_goal"]


def test_an_episode_and_its_update(tiny_config):
    agent = ites.Agent(tiny_config, seed=3)
    assert agent.seed == 3 and agent.total_steps == 0 and agent.in_warm_up
    env = ites.make("HazardReach")
    _, _, steps = run_episode(agent, env, seed=1)
    assert steps == tiny_config.task.episode_len
    rep = agent.update()
    assert isinstance(rep, ites.UpdateReport)
    assert rep.ran and rep.finished and rep.total_steps == steps
    assert rep.to_dict()["total_steps"] == steps
    assert "UpdateReport(" in repr(rep)
    # A second update at the same point does nothing and says so.
    assert not agent.update().ran
    assert isinstance(agent.digest(), int)
    assert agent.subgoal.dtype == np.float32 and agent.subgoal.shape == (2,)
    assert set(agent.act_info) == {"new_subgoal", "warm_up"}
    assert agent.config == tiny_config
    assert agent.lambda_ >= 0.0


def test_update_slice_gives_the_bits_of_update(tiny_config):
    def run(sliced: bool):
        agent = ites.Agent(tiny_config, seed=5)
        env = ites.make("HazardReach")
        for k in range(8):
            run_episode(agent, env, seed=9 if k == 0 else None)
            if sliced:
                while not agent.update_slice(7).finished:
                    assert agent.update_stage is not None
            else:
                agent.update()
        return agent.digest()

    assert run(True) == run(False)


def test_act_writes_into_the_callers_array(tiny_config):
    agent = ites.Agent(tiny_config, seed=1)
    _, o, ag, g = _first_obs()
    agent.begin_episode(o, ag, g)
    out = np.full(2, np.nan, np.float32)
    address = out.ctypes.data
    got = agent.act(o, ag, g, out=out)
    assert got is out
    assert out.ctypes.data == address
    assert np.all(np.isfinite(out)) and np.all(np.abs(out) <= 1.0)
    # Without `out`: a new float32 array.
    agent.step(0.0, 0.0, o, ag, False)
    fresh = agent.act(o, ag, g)
    assert fresh.dtype == np.float32 and fresh.shape == (2,) and fresh is not out
    # A writable view into a larger buffer is filled in place too.
    agent.step(0.0, 0.0, o, ag, False)
    big = np.zeros(6, np.float32)
    view = big[2:4]
    agent.act(o, ag, g, out=view)
    assert np.any(big[2:4] != 0) and np.all(big[:2] == 0) and np.all(big[4:] == 0)


@pytest.mark.parametrize(
    "bad, message",
    [
        (lambda o: o.astype(np.float64), "dtype float64"),
        (lambda o: np.repeat(o, 2)[::2], "non-contiguous"),
        (lambda o: o.tolist(), "got list"),
        (lambda o: o.reshape(2, 2), "2-dimensional"),
        (lambda o: o.astype(np.int32), "dtype int32"),
    ],
)
def test_wrong_arrays_are_a_clear_type_error(tiny_config, bad, message):
    agent = ites.Agent(tiny_config, seed=1)
    _, o, ag, g = _first_obs()
    with pytest.raises(TypeError, match=message) as e:
        agent.begin_episode(bad(o), ag, g)
    assert "obs must be" in str(e.value) and "float32" in str(e.value)
    agent.begin_episode(o, ag, g)
    with pytest.raises(TypeError, match="out must be"):
        agent.act(o, ag, g, out=np.zeros(2, np.float64))
    with pytest.raises(TypeError, match="goal must be"):
        agent.act(o, ag, g.astype(np.float64))


def test_bad_values_are_input_errors_and_change_nothing(tiny_config):
    agent = ites.Agent(tiny_config, seed=1)
    _, o, ag, g = _first_obs()
    with pytest.raises(ites.InputError) as e:
        agent.begin_episode(np.zeros(5, np.float32), ag, g)
    assert e.value.what == "obs" and "length 5" in str(e.value)
    nan = o.copy()
    nan[2] = np.nan
    with pytest.raises(ites.InputError) as e:
        agent.begin_episode(nan, ag, g)
    assert (e.value.what, e.value.index) == ("obs", 2)
    huge = o.copy()
    huge[1] = 1e30
    with pytest.raises(ites.InputError) as e:
        agent.begin_episode(huge, ag, g)
    assert (e.value.what, e.value.index) == ("obs", 1) and "input_limit" in str(e.value)
    agent.begin_episode(o, ag, g)
    out = np.zeros(3, np.float32)
    with pytest.raises(ites.InputError, match="action"):
        agent.act(o, ag, g, out=out)
    assert np.all(out == 0)
    a = agent.act(o, ag, g)
    with pytest.raises(ites.InputError) as e:
        agent.step(float("inf"), 0.0, o, ag, False)
    assert e.value.what == "reward"
    with pytest.raises(ites.InputError):
        agent.update_slice(0)
    agent.step(0.0, 0.0, o, ag, False)
    assert a.shape == (2,)


def test_calls_out_of_order_are_state_errors(tiny_config):
    agent = ites.Agent(tiny_config, seed=1)
    _, o, ag, g = _first_obs()
    with pytest.raises(ites.StateError):
        agent.act(o, ag, g)
    agent.begin_episode(o, ag, g)
    agent.act(o, ag, g)
    with pytest.raises(ites.StateError, match="step"):
        agent.act(o, ag, g)
    assert isinstance(ites.StateError("x"), RuntimeError)


def test_bad_mode_and_memory_limit(tiny_config):
    agent = ites.Agent(tiny_config, seed=1)
    _, o, ag, g = _first_obs()
    with pytest.raises(ValueError, match="mode"):
        agent.begin_episode(o, ag, g, mode="test")
    c = tiny_config.copy().set("memory_limit", 1000)
    with pytest.raises(ites.AgentMemoryError) as e:
        ites.Agent(c, 0)
    assert e.value.limit == 1000 and e.value.needed > 1000
    assert isinstance(e.value, MemoryError)


def test_safety(tiny_config):
    agent = ites.Agent(tiny_config, seed=1)
    _, o, _, _ = _first_obs()
    p = agent.safety(o, np.array([0.5, -0.5], np.float32))
    assert 0.0 <= p <= 1.0
    hrac = ites.Agent(ites.Config.preset("tiny", "hrac", "HazardReach"), 1)
    with pytest.raises(ites.StateError, match="cost model"):
        hrac.safety(o, np.zeros(2, np.float32))


def test_update_releases_the_gil():
    cfg = ites.Config.for_env("HazardReach", "ites", preset="small", steps=3000)
    agent = ites.Agent(cfg, 1)
    env = ites.make("HazardReach")
    for k in range(5):  # past the warm-up: the updates now train every network
        run_episode(agent, env, seed=1 if k == 0 else None)
        agent.update()
    assert not agent.in_warm_up
    run_episode(agent, env)
    window: list[float] = []
    thread = threading.Thread(
        target=lambda: window.extend([time.perf_counter(), agent.update().ran, time.perf_counter()])
    )
    ticks = []
    thread.start()
    while thread.is_alive():
        ticks.append(time.perf_counter())
    thread.join()
    t0, ran, t1 = window
    assert ran and t1 - t0 > 0.005
    # Python kept running while the update trained (the GIL was released).
    inside = [t for t in ticks if t0 + 0.002 < t < t1 - 0.002]
    assert len(inside) > 10, (len(inside), t1 - t0)


def test_checkpoint_round_trip(tiny_config, tmp_path):
    env = ites.make("HazardReach")
    agent = ites.Agent(tiny_config, seed=4)
    for k in range(6):
        run_episode(agent, env, seed=2 if k == 0 else None)
        agent.update()
    data = agent.save_checkpoint()
    assert isinstance(data, bytes) and len(data) > 1000
    # Into an agent of the same configuration (made with another seed), from bytes and from a path.
    other = ites.Agent(tiny_config, seed=99)
    other.load_checkpoint(data)
    assert other.digest() == agent.digest() and other.total_steps == agent.total_steps
    path = tmp_path / "a.ckpt"
    assert agent.save_checkpoint(path) is None
    restored = ites.Agent.from_checkpoint(path)
    also = ites.Agent.from_checkpoint(str(path))
    assert restored.digest() == also.digest() == agent.digest()
    # Both continue with the same actions and the same training.
    a1: list = []
    a2: list = []
    env2 = ites.make("HazardReach")
    run_episode(agent, env, seed=17, actions=a1)
    run_episode(restored, env2, seed=17, actions=a2)
    assert np.array_equal(np.array(a1), np.array(a2))
    agent.update()
    restored.update()
    assert agent.digest() == restored.digest()
    # Pickling goes through a checkpoint.
    assert pickle.loads(pickle.dumps(agent)).digest() == agent.digest()


def test_checkpoint_errors(tiny_config, tmp_path):
    agent = ites.Agent(tiny_config, seed=4)
    data = agent.save_checkpoint()
    other = ites.Agent(tiny_config.copy().set("pid.kp", 0.5), 4)
    with pytest.raises(ites.CheckpointError) as e:
        other.load_checkpoint(data)
    assert e.value.kind == "config_mismatch"
    broken = bytearray(data)
    broken[len(broken) // 2] ^= 0xFF
    with pytest.raises(ites.CheckpointError) as e:
        agent.load_checkpoint(bytes(broken))
    assert e.value.kind == "corrupt"
    with pytest.raises(ites.CheckpointError):
        ites.Agent.from_checkpoint(b"not a checkpoint")
    with pytest.raises(ites.CheckpointError) as e:
        ites.Agent.from_checkpoint(tmp_path / "missing.ckpt")
    assert e.value.kind == "io"
    with pytest.raises(TypeError):
        agent.load_checkpoint(12)
    with pytest.raises(ites.CheckpointError) as e:
        ites.Agent.from_policy(data)
    assert e.value.kind == "wrong_kind"


def test_policy_acts_like_the_agent(tiny_config, tmp_path):
    env = ites.make("HazardReach", mode="eval")
    agent = ites.Agent(tiny_config, seed=4)
    train_env = ites.make("HazardReach")
    for k in range(6):
        run_episode(agent, train_env, seed=2 if k == 0 else None)
        agent.update()
    agent.save_policy(tmp_path / "p.itp")
    policy = ites.Agent.from_policy(tmp_path / "p.itp")
    assert policy.is_policy and "policy=True" in repr(policy)
    a1: list = []
    a2: list = []
    run_episode(agent, env, mode="eval", seed=3, actions=a1)
    run_episode(policy, env, mode="eval", seed=3, actions=a2)
    assert np.array_equal(np.array(a1), np.array(a2))
    _, o, ag, g = _first_obs()
    with pytest.raises(ites.StateError):
        policy.begin_episode(o, ag, g, mode="train")
