"""ites.train: the outputs of `ites train`, its arguments and its errors."""

from __future__ import annotations

import json

import pytest

import ites


def test_train_writes_the_cli_outputs(tmp_path, capsys):
    seen = []
    r = ites.train(
        "HazardReach",
        "ites",
        preset="tiny",
        steps=1600,
        seed=1,
        out=tmp_path / "run",
        eval_every=400,
        eval_episodes=2,
        set={"controller.beta_imagination": 0.5, "manager.td3.batch": 16},
        callback=seen.append,
    )
    printed = capsys.readouterr().out
    assert "ites train: ites on HazardReach (1600 steps, seed 1, preset tiny)" in printed
    assert "step episodes  success" in printed and "done: 1600 steps" in printed
    for f in ["summary.json", "evaluations.csv", "curves.png", "trajectory.png", "policy.itp"]:
        assert (r.out / f).is_file(), f
    assert r.checkpoints and r.checkpoints[-1].name == "step-0000001600.ckpt"
    s = json.loads((r.out / "summary.json").read_text())
    assert s == r.summary
    assert (s["env"], s["algo"], s["preset"], s["seed"], s["steps"]) == (
        "HazardReach",
        "ites",
        "tiny",
        1,
        1600,
    )
    assert len(r.digest) == 16 and int(r.digest, 16) >= 0
    assert r.evaluations and r.evaluations[-1]["step"] == 1600
    assert [e["step"] for e in seen] == [e["step"] for e in r.evaluations]
    assert set(seen[0]) >= {"step", "success_rate", "mean_cost", "mean_reward", "cost_rate", "lambda"}
    assert r.final["mean_reward"] == pytest.approx(r.evaluations[-1]["mean_reward"])
    assert not r.stopped_early
    # The run's configuration is in its checkpoint; the set fields took effect.
    agent = ites.Agent.from_checkpoint(r.checkpoints[-1])
    assert agent.config.get("controller.beta_imagination") == 0.5
    assert agent.config.get("manager.td3.batch") == 16
    assert f"{agent.digest():016x}" == r.digest
    # The policy acts.
    policy = ites.Agent.from_policy(r.policy)
    assert policy.is_policy


def test_quiet_and_set_as_list(tmp_path, capsys):
    r = ites.train(
        "HazardReach",
        preset="tiny",
        steps=400,
        out=tmp_path / "q",
        set=["schedule.eval_episodes=1"],
        checkpoint_every=0,
        verbose=False,
    )
    assert capsys.readouterr().out == ""
    assert not r.checkpoints
    assert r.evaluations[-1]["step"] == 400


def test_train_errors(tmp_path):
    with pytest.raises(ites.ConfigError) as e:
        ites.train(
            "HazardReach", preset="tiny", steps=400, out=tmp_path / "a", set={"pid.kp": -1.0}, verbose=False
        )
    assert e.value.field == "pid.kp"
    with pytest.raises(ValueError, match="FIELD=VALUE"):
        ites.train("HazardReach", preset="tiny", steps=400, out=tmp_path / "b", set=["pid.kp"], verbose=False)
    with pytest.raises(ites.EnvError):
        ites.train("NoSuchEnv", out=tmp_path / "c", verbose=False)
    with pytest.raises(ValueError, match="unknown algorithm"):
        ites.train("HazardReach", "sac", out=tmp_path / "d", verbose=False)
    with pytest.raises(OSError, match="no checkpoints"):
        ites.train(resume=tmp_path / "nothing", verbose=False)

    # An exception in the callback stops the run and is raised.
    def boom(_):
        raise KeyError("from the callback")

    with pytest.raises(KeyError, match="from the callback"):
        ites.train(
            "HazardReach",
            preset="tiny",
            steps=800,
            eval_every=200,
            out=tmp_path / "e",
            callback=boom,
            verbose=False,
        )


def test_train_releases_the_gil(tmp_path):
    import threading
    import time

    done = []
    t = threading.Thread(
        target=lambda: done.append(
            ites.train("HazardReach", preset="tiny", steps=1600, out=tmp_path / "g", verbose=False)
        )
    )
    ticks = 0
    t0 = time.perf_counter()
    t.start()
    while t.is_alive():
        ticks += 1
    elapsed = time.perf_counter() - t0
    t.join()
    assert done and done[0].summary["steps"] == 1600
    # The main thread kept running while the run trained.
    assert elapsed > 0.05 and ticks > 1000, (ticks, elapsed)
