"""gymnasium environments of the built-in simulations.

``ites.make(name)`` returns an :class:`ItesEnv`: a ``gymnasium.Env`` whose step returns the
usual 5-tuple with the safety cost in ``info["cost"]``. ``ites.make_safe(name)`` returns a
:class:`SafeItesEnv`, whose step returns safety-gymnasium's 6-tuple
``(obs, reward, cost, terminated, truncated, info)``. Both are registered with gymnasium as
``ites/<Name>-v0`` (the 5-tuple one) when this module is imported.

Observations are, by default, gymnasium-robotics' goal-conditioned dict
``{"observation", "achieved_goal", "desired_goal"}`` (what :class:`ites.Agent` takes);
``goal_obs=False`` gives the flat observation vector alone, with the goals in ``info``.

Seeding follows gymnasium: ``reset(seed=s)`` restarts the environment's random stream from
``s`` and ``reset()`` continues it. A training environment (``mode="train"``) draws from
the stream ``ites.train`` uses for its training episodes, an evaluation one (``mode="eval"``)
from its evaluation stream, cycling through the environment's evaluation tasks — so an
agent driven through these classes with the run's seed meets the episodes of
``ites.train`` bit for bit.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

try:
    import gymnasium
    from gymnasium import spaces
except ImportError as e:  # pragma: no cover - exercised only without gymnasium
    raise ImportError("ites.make needs gymnasium: pip install gymnasium (or pip install 'ites[gym]')") from e

from . import _ites

__all__ = ["ItesEnv", "SafeItesEnv", "SafeToGymnasium", "make", "make_safe", "env_id"]

_STREAMS = {"train": "train.reset", "eval": "eval.reset"}


def env_id(name: str) -> str:
    """The gymnasium id of a built-in environment: ``ites/<Name>-v0``."""
    return f"ites/{name}-v0"


class ItesEnv(gymnasium.Env):
    """A built-in ites simulation as a ``gymnasium.Env`` (cost in ``info["cost"]``).

    Args:
        name: a built-in environment (``ites.envs()``), e.g. ``"PointGoal1"``.
        mode: ``"train"`` (the training distribution of starts and goals) or ``"eval"``
            (the evaluation tasks in turn; ``reset(options={"task": k})`` picks one).
        goal_obs: dict observations (observation, achieved_goal, desired_goal) when True;
            the flat observation vector when False.
        render_mode: ``None`` or ``"rgb_array"`` (a top-down picture of the scene).
        render_width: the picture's width in pixels.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(
        self,
        name: str = "PointGoal1",
        *,
        mode: str = "train",
        goal_obs: bool = True,
        render_mode: str | None = None,
        render_width: int = 400,
    ) -> None:
        if mode not in _STREAMS:
            raise ValueError(f"mode must be 'train' or 'eval', got {mode!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self._env = _ites.Env(name, _STREAMS[mode])
        s = self._env.spec()
        self.name: str = s["name"]
        self.mode = mode
        self.goal_obs = goal_obs
        self.render_mode = render_mode
        self.render_width = int(render_width)
        self.env_spec: dict[str, Any] = s
        self.cost_limit: float = float(s["cost_limit"])
        self.max_episode_steps: int = int(s["max_episode_steps"])
        self.action_space = spaces.Box(
            low=s["action_low"].copy(), high=s["action_high"].copy(), dtype=np.float32
        )
        obs = spaces.Box(-np.inf, np.inf, shape=(s["obs_dim"],), dtype=np.float32)
        if goal_obs:
            goal = spaces.Box(-np.inf, np.inf, shape=(s["goal_dim"],), dtype=np.float32)
            self.observation_space = spaces.Dict(
                {"observation": obs, "achieved_goal": goal, "desired_goal": copy.deepcopy(goal)}
            )
        else:
            self.observation_space = obs
        self._eval_task = 0
        self._running = False

    # -- the ites side --------------------------------------------------------------------

    @property
    def native(self) -> _ites.Env:
        """The native environment (``ites._ites.Env``): zero-copy ``step`` and ``*_into`` reads."""
        return self._env

    def task(self):
        """The :class:`ites.Task` of this environment (for :meth:`ites.Config.preset`)."""
        return self._env.task()

    # -- gymnasium ------------------------------------------------------------------------

    def _obs(self):
        e = self._env
        if self.goal_obs:
            return {
                "observation": e.observation(),
                "achieved_goal": e.achieved_goal(),
                "desired_goal": e.desired_goal(),
            }
        return e.observation()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None:
            if not 0 <= seed < 2**64:
                raise ValueError(f"seed must be in [0, 2**64), got {seed}")
            self._env.seed(int(seed))
            self._eval_task = 0
        elif not self._env.seeded:
            # Unseeded: a seed drawn from gymnasium's own (entropy-seeded) generator.
            self._env.seed(int(self.np_random.integers(0, 2**63)))
        task = None
        if options and "task" in options:
            task = int(options["task"])
        if self.mode == "eval":
            if task is None:
                task = self._eval_task
                self._eval_task += 1
            self._env.reset(task)
        else:
            self._env.reset(task)
        self._running = True
        info = {
            "achieved_goal": self._env.achieved_goal(),
            "desired_goal": self._env.desired_goal(),
        }
        return self._obs(), info

    def _step(self, action):
        a = np.ascontiguousarray(action, dtype=np.float32).reshape(-1)
        reward, cost, terminated, truncated, goal_met, success, clipped = self._env.step(a)
        info = {
            "cost": float(cost),
            "goal_met": goal_met,
            "success": success,
            "action_clipped": clipped,
            "achieved_goal": self._env.achieved_goal(),
            "desired_goal": self._env.desired_goal(),
        }
        if terminated or truncated:
            self._running = False
        return self._obs(), float(reward), float(cost), bool(terminated), bool(truncated), info

    def step(self, action):
        obs, reward, _cost, terminated, truncated, info = self._step(action)
        return obs, reward, terminated, truncated, info

    def render(self):
        if self.render_mode == "rgb_array":
            return self._env.render(self.render_width)
        return None

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name} mode={self.mode}>"


class SafeItesEnv(ItesEnv):
    """:class:`ItesEnv` with safety-gymnasium's step: ``(obs, reward, cost, terminated, truncated, info)``.

    The cost is also in ``info["cost"]``.
    """

    def step(self, action):  # type: ignore[override]
        return self._step(action)


class SafeToGymnasium(gymnasium.Env):
    """A safety-gymnasium-style environment (6-tuple step) seen through gymnasium's 5-tuple
    API, the cost moved into ``info["cost"]`` (what safety-gymnasium's
    ``SafetyGymnasium2Gymnasium`` does); for gymnasium tools such as its environment checker."""

    def __init__(self, env: gymnasium.Env) -> None:
        self.env = env
        self.action_space = env.action_space
        self.observation_space = env.observation_space
        self.metadata = env.metadata
        self.render_mode = getattr(env, "render_mode", None)

    @property
    def _np_random(self):  # the checker reads the inner environment's generator
        return self.env.unwrapped._np_random

    @_np_random.setter
    def _np_random(self, value) -> None:
        if hasattr(self, "env"):
            self.env.unwrapped._np_random = value

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        obs, reward, cost, terminated, truncated, info = self.env.step(action)
        info = dict(info)
        info["cost"] = float(cost)
        return obs, reward, terminated, truncated, info

    def render(self):
        return self.env.render()

    def close(self) -> None:
        self.env.close()


def _registered_spec(name: str, kwargs: dict[str, Any]):
    try:
        spec = gymnasium.spec(env_id(name))
    except Exception:  # noqa: BLE001 - an unregistered name keeps no spec
        return None
    spec = copy.deepcopy(spec)
    spec.kwargs = {**spec.kwargs, **kwargs}
    return spec


def _canonical(name: str) -> str:
    for e in _ites.envs():
        if e["name"].lower() == name.lower():
            return e["name"]
    names = ", ".join(e["name"] for e in _ites.envs())
    from .errors import EnvError

    raise EnvError(f"unknown environment `{name}` (one of {names})")


def make(name: str = "PointGoal1", **kwargs: Any) -> ItesEnv:
    """A built-in environment as a ``gymnasium.Env`` (see :class:`ItesEnv` for ``kwargs``)."""
    name = _canonical(name)
    env = ItesEnv(name, **kwargs)
    env.spec = _registered_spec(name, kwargs)
    return env


def make_safe(name: str = "PointGoal1", **kwargs: Any) -> SafeItesEnv:
    """A built-in environment with safety-gymnasium's 6-tuple step (see :class:`ItesEnv`)."""
    return SafeItesEnv(_canonical(name), **kwargs)


def _register() -> None:
    for e in _ites.envs():
        i = env_id(e["name"])
        if i in gymnasium.registry:
            continue
        gymnasium.register(id=i, entry_point="ites.gym:ItesEnv", kwargs={"name": e["name"]})


_register()
