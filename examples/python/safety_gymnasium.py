"""Train ITES on the real safety-gymnasium `SafetyPointGoal1-v0` through the `ites` package.

    python examples/python/safety_gymnasium.py [--steps 200000] [--seed 0] [--eval-every 20000]

The ITES kernel drives safety-gymnasium's MuJoCo simulation from Python: `ites.Agent` acts,
safety-gymnasium steps.

Observation and goal mapping (the layout of the built-in `PointGoal1`, the ITES reference's):

- agent step = 2 safety-gymnasium steps with the same action (the reference's action
  repeat); rewards and costs of the two are summed (cost per agent step 0-2); an episode is
  500 agent steps (safety-gymnasium's 1 000 steps), terminated or truncated as it says;
- observation (30 values) = `[robot xy (2), accelerometer (3), velocimeter (3), gyro (3),
  magnetometer (3), hazards lidar (16)]`: the robot xy is `task.agent.pos[:2]`; the sensors
  and the hazards lidar are cut out of safety-gymnasium's flat observation by the names and
  sizes of `task.obs_info.obs_space_dict` (its goal and vases lidars are left out: the goal
  is given to the agent as a position, and the vase costs nothing in Goal1);
- achieved goal = robot xy (`goal_in_obs = [0, 1]`, hidden from the controller as in the
  reference: `controller_sees_xy = False`); desired goal = `task.goal.pos[:2]`, which
  safety-gymnasium moves when the goal is reached (the agent is handed the new one at the
  next `act`);
- task: action bound 1 (safety-gymnasium's actions are in [-1, 1]), subgoals within ±5,
  episode cost limit d = 40 (the reference's for 2 repeats); configuration: the
  `safety-gym-small` preset with its schedule scaled to `--steps`.

Install (safety-gymnasium 1.0.0 pins gymnasium 0.28.1, numpy < 1.24 through
gymnasium-robotics, mujoco 2.3.3 and pygame 2.1.0, which does not build on Python 3.11; and
its dataclasses have numpy-array defaults, which Python 3.11 refuses). What works, in a
venv of its own (docs/python.md):

    pip install numpy==1.23.5 gymnasium==0.28.1 mujoco==2.3.3 gymnasium-robotics==1.2.2 \\
        pettingzoo==1.23.1 jinja2==3.1.4 markupsafe==2.1.5 xmltodict==0.13.0 pyyaml==6.0.2 \\
        imageio==2.36.1
    pip install --no-deps safety-gymnasium==1.0.0
    python examples/python/safety_gymnasium.py --fix-install   # Python 3.11+: the dataclass fix
    pip install ./python                                         # ites itself
"""

from __future__ import annotations

import argparse
import importlib.util
import re
import sys
import time
from pathlib import Path

import numpy as np

# This file is called safety_gymnasium.py: keep its folder off the import path, so that
# `import safety_gymnasium` finds the package, not this script.
_here = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _here]

ENV_ID = "SafetyPointGoal1-v0"
REPEAT = 2
EPISODE_STEPS = 500
COST_LIMIT = 40.0
SENSORS = ("accelerometer", "velocimeter", "gyro", "magnetometer", "hazards_lidar")


def fix_install() -> int:
    """Python 3.11 refuses dataclass fields whose default is a numpy array (an unhashable,
    mutable default); safety-gymnasium 1.0.0 declares `color: np.array = COLOR[...]` and the
    like. This rewrites each such default as `field(default_factory=lambda: ...)` in the
    installed package (idempotent). Returns the number of files changed."""
    spec = importlib.util.find_spec("safety_gymnasium")
    if spec is None or not spec.submodule_search_locations:
        raise SystemExit("safety_gymnasium is not installed")
    root = Path(next(iter(spec.submodule_search_locations)))
    pattern = re.compile(r"^(\s+\w+: np\.(?:array|ndarray)) = (?!field\()(.+?)\s*$")
    changed = 0
    for f in sorted(root.rglob("*.py")):
        lines = f.read_text().splitlines()
        hit = False
        for i, line in enumerate(lines):
            m = pattern.match(line)
            if m:
                lines[i] = f"{m.group(1)} = field(default_factory=lambda: {m.group(2)})"
                hit = True
        if hit:
            text = "\n".join(lines) + "\n"
            if not re.search(r"^from dataclasses import .*\bfield\b", text, re.M):
                text = re.sub(
                    r"^from dataclasses import dataclass$",
                    "from dataclasses import dataclass, field",
                    text,
                    count=1,
                    flags=re.M,
                )
            f.write_text(text)
            changed += 1
            print(f"fixed {f.relative_to(root.parent)}")
    return changed


class PointGoal1:
    """safety-gymnasium's SafetyPointGoal1-v0 seen as the ITES built-in PointGoal1 (see the
    module docstring for the mapping)."""

    def __init__(self) -> None:
        import safety_gymnasium

        self.env = safety_gymnasium.make(ENV_ID)
        self.task = self.env.unwrapped.task
        spaces = list(self.task.obs_info.obs_space_dict.items())
        at, self.cuts = 0, {}
        for name, box in spaces:
            n = int(np.prod(box.shape))
            self.cuts[name] = (at, at + n)
            at += n
        missing = [s for s in SENSORS if s not in self.cuts]
        if missing:
            raise RuntimeError(f"{ENV_ID} has no {missing} in its observation")
        self.obs_dim = 2 + sum(self.cuts[s][1] - self.cuts[s][0] for s in SENSORS)
        self.obs = np.zeros(self.obs_dim, np.float32)
        self.ag = np.zeros(2, np.float32)
        self.g = np.zeros(2, np.float32)

    def ites_task(self):
        import ites

        return ites.Task(
            obs_dim=self.obs_dim,
            goal_dim=2,
            action_dim=2,
            action_scale=[1.0, 1.0],
            goal_in_obs=[0, 1],
            controller_sees_xy=False,
            subgoal_scale=[5.0, 5.0],
            episode_len=EPISODE_STEPS,
            cost_limit=COST_LIMIT,
        )

    def _read(self, flat: np.ndarray) -> None:
        """Fills obs, ag, g (float32, in place) from safety-gymnasium's state."""
        xy = self.task.agent.pos[:2]
        self.obs[:2] = xy
        k = 2
        for s in SENSORS:
            a, b = self.cuts[s]
            self.obs[k : k + b - a] = flat[a:b]
            k += b - a
        self.ag[:] = xy
        self.g[:] = self.task.goal.pos[:2]

    def reset(self, seed: int | None = None) -> None:
        flat, _ = self.env.reset(seed=seed)
        self._read(flat)

    def step(self, action: np.ndarray) -> tuple[float, float, bool, bool]:
        """One agent step: `REPEAT` safety-gymnasium steps. Returns (reward, cost, terminated, truncated)."""
        reward = cost = 0.0
        terminated = truncated = False
        a = action.astype(np.float64)
        for _ in range(REPEAT):
            flat, r, c, terminated, truncated, _ = self.env.step(a)
            reward += float(r)
            cost += float(c)
            if terminated or truncated:
                break
        self._read(flat)
        return reward, cost, terminated, truncated


def episode(agent, env: PointGoal1, mode: str, seed: int | None, action: np.ndarray):
    env.reset(seed)
    agent.begin_episode(env.obs, env.ag, env.g, mode)
    ret = cost = 0.0
    for t in range(EPISODE_STEPS):
        agent.act(env.obs, env.ag, env.g, out=action)
        r, c, terminated, truncated = env.step(action)
        done = terminated or truncated or t == EPISODE_STEPS - 1
        agent.step(r, c, env.obs, env.ag, done)
        ret += r
        cost += c
        if done:
            return ret, cost, t + 1
    raise AssertionError("unreachable")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=int, default=200_000, help="training agent steps")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--preset", default="safety-gym-small")
    p.add_argument("--algo", default="ites")
    p.add_argument("--eval-every", type=int, default=None, help="agent steps between evaluations")
    p.add_argument("--eval-episodes", type=int, default=3)
    p.add_argument("--out", default=None, help="write the final checkpoint and policy here")
    p.add_argument("--fix-install", action="store_true", help="apply the Python 3.11 dataclass fix and exit")
    a = p.parse_args(argv)
    if a.fix_install:
        print(f"{fix_install()} files changed")
        return 0

    import ites

    env, eval_env = PointGoal1(), PointGoal1()
    cfg = ites.Config.preset(a.preset, a.algo, env.ites_task()).scale_schedule_to(a.steps)
    if a.eval_every is not None:
        cfg.set("schedule.eval_every_steps", a.eval_every)
    agent = ites.Agent(cfg, a.seed)
    action = np.zeros(2, np.float32)
    print(f"{a.algo} on {ENV_ID} (safety-gymnasium), {a.steps} steps, seed {a.seed}, preset {a.preset}")
    print("     step episodes   reward     cost  | eval reward   eval cost   lambda")
    t0 = time.monotonic()
    episodes = 0
    evals = []
    while agent.total_steps < a.steps:
        ret, cost, _ = episode(agent, env, "train", a.seed if episodes == 0 else None, action)
        episodes += 1
        rep = agent.update()
        if rep.eval_due or agent.total_steps >= a.steps:
            rs = [
                episode(agent, eval_env, "eval", 10_000 + a.seed if not evals and k == 0 else None, action)
                for k in range(a.eval_episodes)
            ]
            er = float(np.mean([r[0] for r in rs]))
            ec = float(np.mean([r[1] for r in rs]))
            evals.append((agent.total_steps, er, ec))
            print(
                f"{agent.total_steps:>9} {episodes:>8} {ret:>8.2f} {cost:>8.1f}  | {er:>11.2f} {ec:>11.1f} "
                f"{agent.lambda_:>8.4f}",
                flush=True,
            )
    secs = time.monotonic() - t0
    print(
        f"done: {agent.total_steps} steps in {secs:.0f} s ({agent.total_steps / secs:.0f} steps/s), "
        f"digest {agent.digest():016x}"
    )
    if a.out:
        out = Path(a.out)
        out.mkdir(parents=True, exist_ok=True)
        agent.save_checkpoint(out / "final.ckpt")
        agent.save_policy(out / "policy.itp")
        print(f"checkpoint and policy in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
