"""Recordings from Python (docs/recording.md): `Agent.record` and `ites.train(record=…)` write
MCAP files that `ites.replay` re-runs bit for bit; a write failure is a RecordingError and
never changes what the agent does."""

import numpy as np
import pytest

import ites


def _episodes(agent, env, n, *, record_end=False):
    """Runs n training episodes of a native environment with their updates."""
    out = np.zeros(2, dtype=np.float32)  # HazardReach: 2 actions
    for _ in range(n):
        env.reset()
        agent.begin_episode(env.observation(), env.achieved_goal(), env.desired_goal(), "train")
        while True:
            agent.act(env.observation(), env.achieved_goal(), env.desired_goal(), out=out)
            reward, cost, terminated, truncated, *_ = env.step(out)
            done = terminated or truncated
            agent.step(reward, cost, env.observation(), env.achieved_goal(), done)
            if done:
                break
        agent.update()
        if record_end:
            agent.end_episode(False)


def _env():
    env = ites._ites.Env("HazardReach")
    env.seed(0)
    return env


def _cfg():
    return ites.Config.preset("small", "ites", "HazardReach").set("schedule.exploration_steps", 100)


def test_an_agent_s_recording_replays_identically(tmp_path):
    env = _env()
    agent = ites.Agent(_cfg(), seed=3)
    path = tmp_path / "agent.mcap"
    agent.record(path, env="HazardReach", env_version="python test")
    assert agent.recording == path
    _episodes(agent, env, 4, record_end=True)
    agent.close_recording()
    assert agent.recording is None
    r = ites.replay(path)
    assert r["identical"] and r["difference"] is None and r["truncated"] is None, r
    assert (r["episodes"], r["updates"]) == (4, 4)
    assert r["final_digest"] == agent.digest()
    # Recording changes nothing the agent computes.
    twin = ites.Agent(_cfg(), seed=3)
    _episodes(twin, _env(), 4)
    assert twin.digest() == agent.digest()


def test_an_agent_that_has_run_is_recorded_from_its_checkpoint(tmp_path):
    env = _env()
    agent = ites.Agent(_cfg(), seed=4)
    _episodes(agent, env, 2)
    path = tmp_path / "later.mcap"
    agent.record(path)
    with pytest.raises(ites.StateError):
        agent.record(tmp_path / "twice.mcap")
    _episodes(agent, env, 2)
    del agent  # finishes the recording
    r = ites.replay(path)
    assert r["identical"] and r["episodes"] == 2, r


def test_a_failed_write_is_a_recording_error_and_the_agent_runs_on(tmp_path):
    agent = ites.Agent(_cfg(), seed=5)
    with pytest.raises(ites.RecordingError):
        agent.record(tmp_path / "no-such-folder" / "r.mcap")
    assert agent.recording is None
    _episodes(agent, _env(), 2)
    twin = ites.Agent(_cfg(), seed=5)
    _episodes(twin, _env(), 2)
    assert agent.digest() == twin.digest()
    with pytest.raises(ites.StateError):
        agent.end_episode(True)


def test_train_records_a_run_that_replays_and_resimulates(tmp_path):
    path = tmp_path / "run.mcap"
    res = ites.train(env="HazardReach", steps=800, seed=2, out=tmp_path / "run", record=path, verbose=False)
    for resimulate in (False, True):
        r = ites.replay(path, resimulate=resimulate)
        assert r["identical"] and r["truncated"] is None, r
    assert r["final_digest"] != 0 and res.digest


def test_a_changed_file_names_its_difference(tmp_path):
    path = tmp_path / "run.mcap"
    ites.train(env="HazardReach", steps=400, seed=2, out=tmp_path / "run", record=path, verbose=False)
    data = bytearray(path.read_bytes())
    # The reward of the last STEP message: only --resimulate can tell.
    at = data.rfind(b"STEP")
    reward = at + 4 + 8 + 4 * (4 + 2 + 2)
    data[reward] ^= 1
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    r = ites.replay(bad, resimulate=True)
    assert not r["identical"] and "environment reward" in r["difference"]["field"], r
    with pytest.raises(ites.RecordingError):
        ites.replay(tmp_path / "missing.mcap")
