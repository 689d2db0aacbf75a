"""The cost of the Python layer: per-step time of `act` + environment step + `step` driven
from Python against the same loop driven from Rust, and the training steps/s of a Python
loop against `ites.train`.

    python examples/python/overhead.py [--steps 20000] [--train-steps 20000] [--env PointGoal1]

Rows (evaluation episodes: deterministic policies, no training, so that only the per-step
path is timed; median of --repeats):

- rust: `ites._ites.bench_rust_loop`, the loop written in Rust;
- python, native env: `Agent.act(out=...)` and the native environment's zero-copy calls,
  every array preallocated;
- python, gymnasium env: `ites.make(env)` with its dict observations (new arrays per step).

Then training: the gymnasium loop with `update()` at each episode end, against `ites.train`
on the same configuration (the Rust loop; one one-episode evaluation at the end), in steps
per second, the outputs' writing included.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

import ites
from ites import _ites


def python_native(env_name: str, cfg: ites.Config, seed: int, steps: int) -> float:
    agent = ites.Agent(cfg, seed)
    env = ites.make(env_name)
    n = env.native
    n.seed(seed)
    t = cfg.task
    obs, ag, g = (
        np.zeros(t.obs_dim, np.float32),
        np.zeros(t.goal_dim, np.float32),
        np.zeros(t.goal_dim, np.float32),
    )
    action = np.zeros(t.action_dim, np.float32)

    def begin():
        n.reset()
        n.observation(out=obs)
        n.achieved_goal(out=ag)
        n.desired_goal(out=g)
        agent.begin_episode(obs, ag, g, "eval")

    begin()
    t0 = time.perf_counter()
    for _ in range(steps):
        agent.act(obs, ag, g, out=action)
        r, c, term, trunc, *_ = n.step(action)
        n.observation(out=obs)
        n.achieved_goal(out=ag)
        done = term or trunc
        agent.step(r, c, obs, ag, done)
        if done:
            begin()
        else:
            n.desired_goal(out=g)
    return (time.perf_counter() - t0) / steps


def python_gym(env_name: str, cfg: ites.Config, seed: int, steps: int) -> float:
    agent = ites.Agent(cfg, seed)
    env = ites.make(env_name)
    action = np.zeros(cfg.task.action_dim, np.float32)
    obs, _ = env.reset(seed=seed)
    agent.begin_episode(obs["observation"], obs["achieved_goal"], obs["desired_goal"], "eval")
    t0 = time.perf_counter()
    for _ in range(steps):
        agent.act(obs["observation"], obs["achieved_goal"], obs["desired_goal"], out=action)
        obs, r, term, trunc, info = env.step(action)
        agent.step(r, info["cost"], obs["observation"], obs["achieved_goal"], term or trunc)
        if term or trunc:
            obs, _ = env.reset()
            agent.begin_episode(obs["observation"], obs["achieved_goal"], obs["desired_goal"], "eval")
    return (time.perf_counter() - t0) / steps


def python_training(env_name: str, cfg: ites.Config, seed: int, steps: int) -> float:
    """Steps per second of a gymnasium training loop with updates."""
    agent = ites.Agent(cfg, seed)
    env = ites.make(env_name)
    action = np.zeros(cfg.task.action_dim, np.float32)
    t0 = time.perf_counter()
    first = True
    while agent.total_steps < steps:
        obs, _ = env.reset(seed=seed if first else None)
        first = False
        agent.begin_episode(obs["observation"], obs["achieved_goal"], obs["desired_goal"])
        while True:
            agent.act(obs["observation"], obs["achieved_goal"], obs["desired_goal"], out=action)
            obs, r, term, trunc, info = env.step(action)
            agent.step(r, info["cost"], obs["observation"], obs["achieved_goal"], term or trunc)
            if term or trunc:
                break
        agent.update()
    return agent.total_steps / (time.perf_counter() - t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--env", default="PointGoal1")
    p.add_argument("--preset", default=None, help="default: the environment's `ites train` preset")
    p.add_argument("--steps", type=int, default=20_000, help="steps per timing")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--train-steps", type=int, default=20_000, help="0: skip the training comparison")
    a = p.parse_args()
    preset = a.preset or ites.default_preset(a.env)
    cfg = ites.Config.preset(preset, "ites", a.env)
    print(
        f"## Per-step time, {a.env}, preset {preset}, ITES, evaluation episodes "
        f"({a.steps} steps, median of {a.repeats})\n"
    )
    rows = [
        ("rust", lambda: _ites.bench_rust_loop(a.env, cfg, 1, a.steps)),
        ("python, native env", lambda: python_native(a.env, cfg, 1, a.steps)),
        ("python, gymnasium env", lambda: python_gym(a.env, cfg, 1, a.steps)),
    ]
    print("| loop | µs / step | Python overhead, µs / step |\n|---|---|---|")
    # The rows interleaved, repeat by repeat, so that a change of the machine's load meets them all.
    times: dict[str, list[float]] = {name: [] for name, _ in rows}
    for _ in range(a.repeats):
        for name, f in rows:
            times[name].append(f())
    base = None
    for name, _ in rows:
        us = statistics.median(times[name]) * 1e6
        base = us if base is None else base
        print(f"| {name} | {us:.1f} | {us - base:+.1f} |")
    if a.train_steps > 0:
        # One evaluation of one episode at the end only, so that both loops time training.
        tcfg = ites.Config.for_env(a.env, "ites", preset=preset, steps=a.train_steps)
        tcfg.set("schedule.eval_every_steps", a.train_steps).set("schedule.eval_episodes", 1)
        py = python_training(a.env, tcfg, 1, a.train_steps)
        t0 = time.perf_counter()
        r = ites.train(
            a.env,
            "ites",
            preset=preset,
            steps=a.train_steps,
            seed=1,
            out="runs/overhead-train",
            eval_every=a.train_steps,
            eval_episodes=1,
            checkpoint_every=0,
            verbose=False,
        )
        rust = r.summary["steps"] / (time.perf_counter() - t0)
        print(f"\n## Training, {a.env}, preset {preset}, {a.train_steps} steps (one 1-episode evaluation)\n")
        print("| loop | steps / s |\n|---|---|")
        print(f"| python (gymnasium env, update per episode) | {py:.0f} |")
        print(f"| ites.train (the Rust loop of `ites train`) | {rust:.0f} |")


if __name__ == "__main__":
    main()
