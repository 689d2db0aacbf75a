"""Determinism: the same seed gives the same actions and digest through Python as through Rust.

The Rust side is `ites._ites.reference_run`: the kernel's own training loop
(`ites::train::Trainer`, what `ites train` runs) for its final digest, and the same loop
written out in Rust for the action of every step; the Python side drives `ites.Agent`
through the gymnasium environments. With
`ITES_CLI` pointing at an `ites` binary built from the same sources, `ites.train` is also
compared with `ites train` itself, file by file.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

import ites
from ites import _ites


def python_run(env_name: str, cfg: ites.Config, seed: int, episodes: int, eval_episodes: int):
    """Trainer's loop written in Python: training episodes on a `train` environment seeded with
    the run's seed, and `eval_episodes` evaluation episodes on an `eval` one whenever an update
    says an evaluation is due."""
    agent = ites.Agent(cfg, seed)
    train_env = ites.make(env_name)
    eval_env = ites.make(env_name, mode="eval")
    actions = []
    buf = np.zeros(cfg.task.action_dim, np.float32)

    def episode(env, mode, reseed):
        obs, _ = env.reset(seed=seed) if reseed else env.reset()
        agent.begin_episode(obs["observation"], obs["achieved_goal"], obs["desired_goal"], mode)
        while True:
            agent.act(obs["observation"], obs["achieved_goal"], obs["desired_goal"], out=buf)
            actions.append(buf.copy())
            obs, r, terminated, truncated, info = env.step(buf)
            agent.step(r, info["cost"], obs["observation"], obs["achieved_goal"], terminated or truncated)
            if terminated or truncated:
                return

    evals = 0
    for k in range(episodes):
        episode(train_env, "train", k == 0)
        if agent.update().eval_due and eval_episodes > 0:
            for j in range(eval_episodes):
                episode(eval_env, "eval", evals == 0 and j == 0)
            evals += 1
    return np.stack(actions), agent.digest(), evals


@pytest.mark.parametrize(
    "env_name, preset, algo, episodes",
    [
        ("HazardReach", "tiny", "ites", 40),
        ("HazardReach", "tiny", "td3-lag", 30),
        ("PointGoal1", "tiny", "ites", 4),
        ("SafePusher", "tiny", "hrac-lag", 6),
    ],
)
def test_python_loop_gives_the_bits_of_the_rust_loop(env_name, preset, algo, episodes):
    cfg = ites.Config.preset(preset, algo, env_name)
    steps = episodes * cfg.task.episode_len
    cfg.scale_schedule_to(steps)
    cfg.set("schedule.eval_every_steps", max(1, steps // 4))
    rust_actions, _, _, rust_digest, rust_evals, trainer_digest = _ites.reference_run(
        env_name, cfg, 7, episodes, 2
    )
    assert rust_digest == trainer_digest
    py_actions, py_digest, py_evals = python_run(env_name, cfg, 7, episodes, 2)
    assert rust_evals == py_evals and rust_evals >= 1
    assert py_actions.shape == rust_actions.reshape(-1, cfg.task.action_dim).shape
    assert np.array_equal(py_actions.reshape(-1), rust_actions)
    assert py_digest == rust_digest
    # The agent learned something: the digest moved from its initial value.
    assert rust_digest != ites.Agent(cfg, 7).digest()


def test_seeds_matter():
    cfg = ites.Config.preset("tiny", "ites", "HazardReach").scale_schedule_to(2000)
    a = _ites.reference_run("HazardReach", cfg, 1, 12)
    b = _ites.reference_run("HazardReach", cfg, 1, 12)
    c = _ites.reference_run("HazardReach", cfg, 2, 12)
    assert np.array_equal(a[0], b[0]) and a[3] == b[3]
    assert not np.array_equal(a[0], c[0]) and a[3] != c[3]


def test_train_is_reproducible_and_resumes_bit_for_bit(tmp_path):
    kw = dict(env="HazardReach", preset="tiny", steps=2400, seed=3, eval_every=600, verbose=False)
    whole = ites.train(out=tmp_path / "whole", **kw)
    again = ites.train(out=tmp_path / "again", **kw)
    assert whole.digest == again.digest and whole.evaluations == again.evaluations

    # Stopped by the callback at the first evaluation, then resumed from its checkpoint.
    seen = []

    def stop_at_first(e):
        seen.append(e)
        return False

    part = ites.train(out=tmp_path / "part", callback=stop_at_first, **kw)
    assert part.stopped_early and len(seen) == 1 and seen[0]["step"] < 2400
    assert part.checkpoints
    resumed = ites.train(resume=tmp_path / "part", verbose=False)
    assert resumed.summary["steps"] == whole.summary["steps"]
    assert resumed.digest == whole.digest
    assert resumed.evaluations == whole.evaluations
    assert (tmp_path / "whole" / "policy.itp").read_bytes() == (tmp_path / "part" / "policy.itp").read_bytes()


def _cli() -> str | None:
    return os.environ.get("ITES_CLI") or None


@pytest.mark.skipif(_cli() is None, reason="set ITES_CLI to an `ites` binary of the same sources")
def test_train_matches_the_cli(tmp_path):
    args = ["--env", "HazardReach", "--preset", "tiny", "--steps", "2000", "--seed", "5"]
    args += ["--set", "controller.beta_imagination=0.25", "--quiet"]
    subprocess.run([_cli(), "train", *args, "--out", str(tmp_path / "cli")], check=True, capture_output=True)
    py = ites.train(
        "HazardReach",
        preset="tiny",
        steps=2000,
        seed=5,
        set={"controller.beta_imagination": 0.25},
        out=tmp_path / "py",
        verbose=False,
    )
    cli = tmp_path / "cli"
    assert (cli / "summary.json").read_text().count(py.digest) == 1
    for f in ["evaluations.csv", "policy.itp", "trajectory.png", "curves.png"]:
        assert (cli / f).read_bytes() == (py.out / f).read_bytes(), f
    names = lambda d: sorted(p.name for p in (d / "checkpoints").iterdir())  # noqa: E731
    assert names(cli) == names(py.out)

    # Each resumes the other's run directory: `ites train --resume` reads a run of ites.train.
    more = ["--steps", "2400", "--quiet"]
    subprocess.run([_cli(), "train", "--resume", str(py.out), *more], check=True, capture_output=True)
    cont = ites.train(resume=cli, steps=2400, verbose=False)
    assert Path(py.out / "summary.json").read_text().count(cont.digest) == 1
