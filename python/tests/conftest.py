"""Shared helpers of the ites Python tests."""

from __future__ import annotations

import numpy as np
import pytest

import ites


@pytest.fixture
def tiny_config() -> ites.Config:
    """The `tiny` preset on HazardReach with a schedule scaled to 3 000 steps (learns quickly)."""
    return ites.Config.preset("tiny", "ites", "HazardReach").scale_schedule_to(3000)


def run_episode(agent: ites.Agent, env, mode: str = "train", seed: int | None = None, actions=None):
    """One episode of `env` (an ites gymnasium env with dict observations) with `agent`;
    appends every action to `actions` when given. Returns the episode's (reward, cost, steps)."""
    obs, _ = env.reset(seed=seed)
    agent.begin_episode(obs["observation"], obs["achieved_goal"], obs["desired_goal"], mode)
    buf = np.zeros(env.action_space.shape[0], np.float32)
    ret = cost = 0.0
    steps = 0
    while True:
        agent.act(obs["observation"], obs["achieved_goal"], obs["desired_goal"], out=buf)
        if actions is not None:
            actions.append(buf.copy())
        obs, r, terminated, truncated, info = env.step(buf)
        agent.step(r, info["cost"], obs["observation"], obs["achieved_goal"], terminated or truncated)
        ret += r
        cost += info["cost"]
        steps += 1
        if terminated or truncated:
            return ret, cost, steps
