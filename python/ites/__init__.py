"""ites: ITES ("Imagine To Ensure Safety in Hierarchical RL") from Python.

The deterministic Rust kernel's agent, configuration, built-in simulations and training loop:

- :class:`Config` — ``Config.preset(preset, algo, task)`` and ``.set("field", value)``;
- :class:`Agent` — ``Agent(config, seed)`` with ``begin_episode``, ``act``, ``step``,
  ``update``, ``safety``, ``digest`` and checkpoints;
- :func:`make` / :func:`make_safe` — gymnasium environments of the built-in simulations
  (needs gymnasium);
- :func:`train` — the loop of ``ites train``, with the same outputs;
- ``python -m ites.sweep`` — grids of runs on Ray, or local processes.
"""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import _ites, errors
from ._ites import (
    KERNEL_VERSION,
    Agent,
    Config,
    Task,
    UpdateReport,
    __version__,
    algos,
    default_preset,
    default_steps_for,
    presets,
    replay,
)
from ._ites import envs as _envs
from .errors import (
    AgentMemoryError,
    CheckpointError,
    ConfigError,
    DivergedError,
    EnvError,
    Error,
    InputError,
    RecordingError,
    StateError,
)

__all__ = [
    "Agent",
    "AgentMemoryError",
    "CheckpointError",
    "Config",
    "ConfigError",
    "DivergedError",
    "EnvError",
    "Error",
    "InputError",
    "KERNEL_VERSION",
    "RecordingError",
    "StateError",
    "replay",
    "Task",
    "TrainResult",
    "UpdateReport",
    "__version__",
    "algos",
    "default_preset",
    "default_steps_for",
    "envs",
    "errors",
    "make",
    "make_safe",
    "presets",
    "train",
]


def envs() -> list[dict[str, Any]]:
    """The built-in environments: name, description, family, sizes, bounds, horizon, cost limit."""
    return _envs()


def make(name: str = "PointGoal1", **kwargs: Any):
    """A built-in environment as a ``gymnasium.Env``; the cost is in ``info["cost"]``.

    ``kwargs``: ``mode`` ("train" or "eval"), ``goal_obs`` (dict observations, default True),
    ``render_mode`` (None or "rgb_array"), ``render_width``. See :class:`ites.gym.ItesEnv`.
    """
    from . import gym as _gym

    return _gym.make(name, **kwargs)


def make_safe(name: str = "PointGoal1", **kwargs: Any):
    """A built-in environment whose ``step`` returns safety-gymnasium's 6-tuple
    ``(obs, reward, cost, terminated, truncated, info)``; same ``kwargs`` as :func:`make`."""
    from . import gym as _gym

    return _gym.make_safe(name, **kwargs)


@dataclass
class TrainResult:
    """What :func:`train` wrote: the output directory and what its files hold."""

    out: Path
    #: summary.json (env, algo, preset, seed, steps, seconds, final, memory_bytes, digest, ...).
    summary: dict[str, Any]
    #: evaluations.csv, one dict per evaluation (step, episodes, success_rate, ...).
    evaluations: list[dict[str, float]] = field(default_factory=list)
    #: The callback returned False and the run stopped before its step budget.
    stopped_early: bool = False

    @property
    def digest(self) -> str:
        """The final agent digest, as in summary.json (16 hex digits)."""
        return self.summary["digest"]

    @property
    def final(self) -> dict[str, float]:
        """The last evaluation's numbers (summary.json's ``final``)."""
        return self.summary["final"]

    @property
    def policy(self) -> Path:
        return self.out / "policy.itp"

    @property
    def checkpoints(self) -> list[Path]:
        return sorted((self.out / "checkpoints").glob("*.ckpt"))


def _read_evaluations(path: Path) -> list[dict[str, float]]:
    rows: list[dict[str, float]] = []
    if not path.exists():
        return rows
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            rows.append({k: (int(v) if k in ("step", "episodes") else float(v)) for k, v in r.items()})
    return rows


def _set_list(set: Mapping[str, Any] | Iterable[str] | None) -> list[str]:  # noqa: A002
    if set is None:
        return []
    if isinstance(set, Mapping):
        import numbers

        out = []
        for k, v in set.items():
            if isinstance(v, bool):
                raise TypeError(f"set[{k!r}]: a configuration value is a number, not a bool")
            if isinstance(v, numbers.Integral):
                out.append(f"{k}={int(v)}")
            elif isinstance(v, numbers.Real):
                out.append(f"{k}={float(v)!r}")  # the shortest decimal of the double
            else:
                out.append(f"{k}={v}")
        return out
    if isinstance(set, str):
        return [set]
    return [str(s) for s in set]


def train(
    env: str = "PointGoal1",
    algo: str = "ites",
    *,
    steps: int | None = None,
    seed: int = 0,
    out: str | os.PathLike[str] | None = None,
    preset: str | None = None,
    reference_schedule: bool = False,
    eval_every: int | None = None,
    eval_episodes: int | None = None,
    set: Mapping[str, Any] | Iterable[str] | None = None,  # noqa: A002 - the CLI's name
    checkpoint_every: int | None = None,
    keep_checkpoints: int = 2,
    resume: str | os.PathLike[str] | None = None,
    record: str | os.PathLike[str] | None = None,
    verbose: bool = True,
    callback: Callable[[dict[str, float]], Any] | None = None,
) -> TrainResult:
    """Trains an agent in a built-in environment: the loop of ``ites train``, with its outputs.

    The arguments are those of ``ites train`` (``--env``, ``--algo``, ``--steps``, ``--seed``,
    ``--out``, ``--preset``, ``--reference-schedule``, ``--eval-every``, ``--eval-episodes``,
    ``--set`` — a dict ``{"field": value}`` or ``["field=value", ...]`` —,
    ``--checkpoint-every``, ``--keep-checkpoints``, ``--resume``, ``--record``: an MCAP
    recording of every episode, which :func:`ites.replay` re-runs). It writes the same files to
    ``out`` (default ``runs/<env>-<algo>-s<seed>``): summary.json, evaluations.csv, curves.png,
    trajectory.png, policy.itp and checkpoints/, which ``ites train --resume`` and ``ites eval``
    read; the same seed gives the same evaluations and final digest as the CLI.

    ``verbose`` prints the lines of ``ites train --quiet``. ``callback(evaluation)`` is called
    after every evaluation with its numbers; returning ``False`` stops the run (the outputs are
    still written). The GIL is released while the agent trains; Ctrl-C stops the run between
    episodes (the checkpoints written so far can be resumed).
    """
    out_dir, stopped = _ites.train(
        env=env,
        algo=algo,
        steps=steps,
        seed=seed,
        out=None if out is None else os.fspath(out),
        preset=preset,
        reference_schedule=reference_schedule,
        eval_every=eval_every,
        eval_episodes=eval_episodes,
        set=_set_list(set),
        checkpoint_every=checkpoint_every,
        keep_checkpoints=keep_checkpoints,
        resume=None if resume is None else os.fspath(resume),
        record=None if record is None else os.fspath(record),
        verbose=verbose,
        callback=callback,
    )
    out_path = Path(out_dir)
    summary = json.loads((out_path / "summary.json").read_text())
    evaluations = _read_evaluations(out_path / "evaluations.csv")
    return TrainResult(out=out_path, summary=summary, evaluations=evaluations, stopped_early=stopped)
