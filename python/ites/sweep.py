"""Sweeps: a grid of environments × algorithms × seeds, on Ray or on local processes.

    python -m ites.sweep --env PointGoal1 --algos ites,hrac,hrac-lag,td3-lag --seeds 5 \\
        --steps 400000 --out runs/sweep [--ray auto | --ray HOST:PORT] [--jobs 2]

Every run is one single-threaded ``ites.train`` (a Ray task asking for one CPU, or a local
process), written to ``OUT/runs/<env>-<algo>-s<seed>/`` with the outputs of ``ites train``,
checkpoints included: a run whose worker was lost is retried (``--retries``) and resumes from
its newest checkpoint when the output directory is on storage the nodes share, and restarts
otherwise (the same bits either way). A run already finished in ``OUT`` is read back, not
run again. The summaries are collected into ``OUT/results.md`` (the markdown table of
``ites sweep``, one per environment), ``OUT/evaluations.csv`` and ``OUT/curves.png``
(``curves-<env>.png`` with several environments). Without ``--ray`` (or without Ray
installed) the runs go to ``--jobs`` local processes. docs/sweeps.md says how to point it at
a cluster.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import math
import multiprocessing
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["Run", "grid", "run_one", "sweep", "write_tables", "main"]


@dataclass(frozen=True)
class Run:
    """One cell of the grid."""

    env: str
    algo: str
    seed: int
    steps: int | None
    preset: str | None
    out: str
    checkpoint_every: int | None = None
    set: tuple[str, ...] = ()


def grid(
    envs: Sequence[str],
    algos: Sequence[str],
    seeds: int,
    out: str | os.PathLike[str],
    steps: int | None = None,
    preset: str | None = None,
    checkpoint_every: int | None = None,
    set: Sequence[str] = (),  # noqa: A002 - the CLI's name
) -> list[Run]:
    """Every (environment, algorithm, seed) of the grid, each with its output directory."""
    root = Path(out) / "runs"
    return [
        Run(e, a, s, steps, preset, str(root / f"{e}-{a}-s{s}"), checkpoint_every, tuple(set))
        for e in envs
        for a in algos
        for s in range(seeds)
    ]


def _finished(run: Run) -> dict[str, Any] | None:
    """The result of a run already complete in its directory (its summary reached the budget)."""
    out = Path(run.out)
    try:
        summary = json.loads((out / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    if not (out / "policy.itp").exists():
        return None
    import ites

    steps = run.steps if run.steps is not None else ites.default_steps_for(summary["preset"])
    if summary.get("steps", 0) < steps:
        return None
    from ites import _read_evaluations

    return {"run": run, "summary": summary, "evaluations": _read_evaluations(out / "evaluations.csv")}


def run_one(run: Run) -> dict[str, Any]:
    """Trains one cell (resuming from its newest checkpoint when there is one) and returns
    ``{"run", "summary", "evaluations"}``. What a Ray task or a local process runs."""
    import ites

    done = _finished(run)
    if done is not None:
        return done
    out = Path(run.out)
    ckpts = sorted((out / "checkpoints").glob("*.ckpt")) if (out / "checkpoints").is_dir() else []
    if ckpts:
        try:
            r = ites.train(resume=out, steps=run.steps, verbose=False)
        except ites.Error:
            r = None  # unreadable checkpoints (a torn copy): start again
        if r is not None:
            return {"run": run, "summary": r.summary, "evaluations": r.evaluations}
    r = ites.train(
        run.env,
        run.algo,
        steps=run.steps,
        seed=run.seed,
        out=out,
        preset=run.preset,
        set=list(run.set),
        checkpoint_every=run.checkpoint_every,
        verbose=False,
    )
    return {"run": run, "summary": r.summary, "evaluations": r.evaluations}


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _report(res: dict[str, Any] | BaseException, run: Run, seconds: float) -> None:
    if isinstance(res, BaseException):
        _say(f"{run.env} {run.algo} seed {run.seed}: {res}")
        return
    f = _final(res["evaluations"])
    _say(
        f"{run.env} {run.algo} seed {run.seed}: success {f['success_rate']:.2f} goals "
        f"{f['goals_per_episode']:.2f} reward {f['mean_reward']:.2f} cost {f['mean_cost']:.2f} "
        f"({seconds:.0f} s)"
    )


def _run_local(runs: list[Run], jobs: int) -> list[dict[str, Any] | BaseException]:
    results: list[dict[str, Any] | BaseException] = [RuntimeError("not run")] * len(runs)
    ctx = multiprocessing.get_context("spawn")
    started = {}
    with cf.ProcessPoolExecutor(max_workers=max(1, jobs), mp_context=ctx) as pool:
        futures = {}
        for i, r in enumerate(runs):
            futures[pool.submit(run_one, r)] = i
            started[i] = time.monotonic()
        for fut in cf.as_completed(futures):
            i = futures[fut]
            try:
                results[i] = fut.result()
            except BaseException as e:  # noqa: BLE001 - a failed run is reported, not fatal
                results[i] = e
            _report(results[i], runs[i], time.monotonic() - started[i])
    return results


def _run_ray(runs: list[Run], address: str, retries: int) -> list[dict[str, Any] | BaseException]:
    import ray

    if not ray.is_initialized():
        ray.init(address=address, log_to_driver=False)
    # One single-threaded training per task; a task whose worker dies is retried.
    task = ray.remote(num_cpus=1, max_retries=retries, retry_exceptions=False)(run_one)
    t0 = time.monotonic()
    refs = [task.remote(r) for r in runs]
    index = {ref: i for i, ref in enumerate(refs)}
    results: list[dict[str, Any] | BaseException] = [RuntimeError("not run")] * len(runs)
    pending = list(refs)
    while pending:
        ready, pending = ray.wait(pending, num_returns=1)
        for ref in ready:
            i = index[ref]
            try:
                results[i] = ray.get(ref)
            except BaseException as e:  # noqa: BLE001
                results[i] = e
            _report(results[i], runs[i], time.monotonic() - t0)
    return results


def _final(evals: list[dict[str, float]]) -> dict[str, float]:
    """A run's final numbers as ``ites sweep`` takes them: the mean of the last two
    evaluations (one when there is one), the cost rate of the last."""
    tail = evals[-2:]
    f = dict(tail[-1])
    for k in ("success_rate", "goals_per_episode", "mean_cost", "mean_reward"):
        f[k] = sum(e[k] for e in tail) / len(tail)
    return f


def _mean(runs: list[dict[str, Any]], key: str, k: int) -> float:
    """The mean over `runs` of evaluation `k`'s `key`."""
    return sum(r["evaluations"][k][key] for r in runs) / len(runs)


def _num(x: float) -> str:
    """A number as Rust's `{}` writes it (the CLI's CSV): shortest round trip, no exponent."""
    import numpy as np

    return np.format_float_positional(float(x), trim="-")


def _ms(v: list[float]) -> str:
    m = sum(v) / max(len(v), 1)
    sd = math.sqrt(sum((x - m) ** 2 for x in v) / max(len(v), 1))
    return f"{m:.2f} ± {sd:.2f}"


def write_tables(
    results: list[dict[str, Any]],
    out: str | os.PathLike[str],
    envs: Sequence[str],
    algos: Sequence[str],
    seeds: int,
    steps: int | None,
    preset: str | None,
    seconds: float,
) -> str:
    """``results.md``, ``evaluations.csv`` and the curves, in the format of ``ites sweep``.
    Returns the markdown."""
    import ites
    from ites import _ites

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    order = [a for a, _ in ites.algos()]
    md_all = []
    csv = ["algo,seed,step,success_rate,goals_per_episode,mean_reward,mean_cost,cost_rate"]
    if len(envs) > 1:
        csv[0] = "env," + csv[0]
    for env in envs:
        p = preset or ites.default_preset(env)
        n_steps = steps if steps is not None else ites.default_steps_for(p)
        limit = next(e["cost_limit"] for e in ites.envs() if e["name"].lower() == env.lower())
        limit_s = f"{limit:g}"
        md = [
            "| algorithm | success rate | goals / episode | reward | "
            f"episode cost (d = {limit_s}) | cost rate |",
            "|---|---|---|---|---|---|",
        ]
        curves = []
        mine = [r for r in results if r["run"].env == env]
        for algo in algos:
            runs = sorted((r for r in mine if r["run"].algo == algo), key=lambda r: r["run"].seed)
            runs = [r for r in runs if r["evaluations"]]
            if not runs:
                continue
            fin = [_final(r["evaluations"]) for r in runs]
            cols = ("success_rate", "goals_per_episode", "mean_reward", "mean_cost", "cost_rate")
            md.append(f"| {algo} | " + " | ".join(_ms([f[c] for f in fin]) for c in cols) + " |")
            n_eval = min(len(r["evaluations"]) for r in runs)
            xs = [float(runs[0]["evaluations"][k]["step"]) for k in range(n_eval)]
            perf = [(xs[k], _mean(runs, "mean_reward", k)) for k in range(n_eval)]
            cost = [(xs[k], _mean(runs, "mean_cost", k)) for k in range(n_eval)]
            curves.append((algo, perf, cost))
        for r in sorted(
            mine, key=lambda r: (order.index(r["run"].algo) if r["run"].algo in order else 99, r["run"].seed)
        ):
            for e in r["evaluations"]:
                nums = [
                    e[k]
                    for k in ("success_rate", "goals_per_episode", "mean_reward", "mean_cost", "cost_rate")
                ]
                row = f"{r['run'].algo},{r['run'].seed},{e['step']}," + ",".join(_num(x) for x in nums)
                csv.append(f"{env},{row}" if len(envs) > 1 else row)
        header = (
            f"# Sweep: {','.join(algos)} on {env}, preset {p}, {n_steps} steps per run, "
            f"{seeds} seeds ({seconds:.0f} s wall clock)\n\n"
        )
        md_all.append(header + "\n".join(md) + "\n")
        png = out / ("curves.png" if len(envs) == 1 else f"curves-{env}.png")
        _ites.sweep_plot(curves, float(limit), str(png))
    text = "\n".join(md_all)
    (out / "results.md").write_text(text)
    (out / "evaluations.csv").write_text("\n".join(csv) + "\n")
    return text


def sweep(
    envs: Sequence[str] = ("PointGoal1",),
    algos: Sequence[str] = ("ites", "hrac", "hrac-lag", "td3-lag"),
    seeds: int = 3,
    steps: int | None = None,
    preset: str | None = None,
    out: str | os.PathLike[str] = "runs/sweep",
    jobs: int = 2,
    ray_address: str | None = None,
    retries: int = 3,
    checkpoint_every: int | None = None,
    set: Sequence[str] = (),  # noqa: A002
    log: Callable[[str], None] = _say,
) -> str:
    """Runs the grid (on Ray at ``ray_address`` when given, else on ``jobs`` local processes)
    and writes the tables; returns the markdown."""
    import ites

    for a in algos:
        if a not in [x for x, _ in ites.algos()]:
            raise ValueError(f"unknown algorithm `{a}`")
    runs = grid(envs, algos, seeds, out, steps, preset, checkpoint_every, set)
    t0 = time.monotonic()
    if ray_address is not None:
        try:
            import ray  # noqa: F401
        except ImportError:
            log("ray is not installed: running on local processes instead (pip install 'ray>=2.9')")
            ray_address = None
    if ray_address is not None:
        log(f"ites sweep: {len(runs)} runs on Ray ({ray_address})")
        results = _run_ray(runs, ray_address, retries)
    else:
        log(f"ites sweep: {len(runs)} runs on {max(1, jobs)} local processes")
        results = _run_local(runs, jobs)
    ok = [r for r in results if not isinstance(r, BaseException)]
    md = write_tables(ok, out, envs, algos, seeds, steps, preset, time.monotonic() - t0)
    failed = len(results) - len(ok)
    if failed:
        log(f"{failed} of {len(results)} runs failed")
    return md


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m ites.sweep",
        description="Train a grid of environments x algorithms x seeds (on Ray or local processes) "
        "and write the table and plot of `ites sweep`.",
    )
    p.add_argument("--env", default="PointGoal1", help="environment(s), comma-separated")
    p.add_argument("--algos", default="ites,hrac,hrac-lag,td3-lag", help="comma-separated algorithms")
    p.add_argument("--seeds", type=int, default=3, help="number of seeds (0, 1, ...)")
    p.add_argument("--steps", type=int, default=None, help="training steps per run (default: the preset's)")
    p.add_argument("--preset", default=None, help="hyperparameter preset (default: the environment's)")
    p.add_argument("--jobs", type=int, default=2, help="local processes (without --ray)")
    p.add_argument("--out", default="runs/sweep", help="output directory")
    p.add_argument(
        "--ray",
        metavar="ADDRESS",
        default=None,
        help="Ray cluster address ('auto', 'HOST:PORT', 'ray://HOST:10001'; 'local': a Ray on this machine)",
    )
    p.add_argument("--retries", type=int, default=3, help="retries of a run whose Ray worker was lost")
    p.add_argument(
        "--checkpoint-every",
        type=int,
        default=None,
        help="checkpoint every this many steps (default: at every evaluation)",
    )
    p.add_argument(
        "--set", action="append", default=[], metavar="FIELD=VALUE", help="override a configuration field"
    )
    a = p.parse_args(argv)
    envs = [e.strip() for e in a.env.split(",") if e.strip()]
    algos = [x.strip() for x in a.algos.split(",") if x.strip()]
    address = None if a.ray is None else (None if a.ray == "local" else a.ray)
    local_ray = a.ray == "local"
    if local_ray:
        # A Ray head of this process, bound to the loopback address only, stopped at the end.
        import ray

        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        ray.init(
            num_cpus=max(1, a.jobs),
            include_dashboard=False,
            log_to_driver=False,
            _node_ip_address="127.0.0.1",
        )
        address = "local"
    try:
        md = sweep(
            envs,
            algos,
            a.seeds,
            a.steps,
            a.preset,
            a.out,
            a.jobs,
            address,
            a.retries,
            a.checkpoint_every,
            a.set,
        )
    finally:
        if local_ray:
            import ray

            ray.shutdown()
    print(md)
    return 0


if __name__ == "__main__":
    # Run the functions of the module `ites.sweep` (not of `__main__`), so that Ray workers and
    # spawned processes import them from the installed package.
    from ites.sweep import main as _main

    sys.exit(_main())
