"""python -m ites.sweep: local processes, and (when Ray is installed) a Ray head of its own
bound to the loopback address, stopped by the sweep itself; both bounded in time."""

from __future__ import annotations

import importlib.util
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

ARGS = ["--env", "HazardReach", "--algos", "ites,hrac", "--seeds", "2", "--steps", "480", "--preset", "tiny"]


def _loopback_only() -> list[str] | None:
    """A command prefix that runs its command in a network namespace of its own holding only
    the loopback interface (so that a Ray head, whose servers listen on every interface, is
    reachable on 127.0.0.1 alone), or None where namespaces cannot be made."""
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return None
    probe = subprocess.run(["unshare", "-n", "true"], capture_output=True, timeout=30)
    if probe.returncode != 0:
        return None
    return ["unshare", "-n", "sh", "-c", 'ip link set lo up && exec "$0" "$@"']


def _sweep(
    out: Path, *extra: str, timeout: float = 300, prefix: list[str] | None = None
) -> subprocess.CompletedProcess:
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0", PYTHONDONTWRITEBYTECODE="1")
    p = subprocess.Popen(
        [*(prefix or []), sys.executable, "-m", "ites.sweep", *ARGS, "--out", str(out), *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=out.parent,
        start_new_session=True,  # its own process group: a timeout ends it and its children
    )
    try:
        stdout, stderr = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.communicate()
        raise
    assert p.returncode == 0, stderr
    return subprocess.CompletedProcess(p.args, p.returncode, stdout, stderr)


def _check_outputs(out: Path, stdout: str) -> None:
    md = (out / "results.md").read_text()
    assert md.startswith("# Sweep: ites,hrac on HazardReach, preset tiny, 480 steps per run, 2 seeds")
    lines = md.splitlines()
    assert (
        "| algorithm | success rate | goals / episode | reward | episode cost (d = 2) | cost rate |" in lines
    )
    rows = [line for line in lines if line.startswith("| ites |") or line.startswith("| hrac |")]
    assert len(rows) == 2 and all(line.count("±") == 5 for line in rows)
    assert md.strip() in stdout
    csv = (out / "evaluations.csv").read_text().splitlines()
    assert csv[0] == "algo,seed,step,success_rate,goals_per_episode,mean_reward,mean_cost,cost_rate"
    assert {tuple(r.split(",")[:2]) for r in csv[1:]} == {
        ("ites", "0"),
        ("ites", "1"),
        ("hrac", "0"),
        ("hrac", "1"),
    }
    assert (out / "curves.png").read_bytes()[:4] == b"\x89PNG"
    for run in ["HazardReach-ites-s0", "HazardReach-hrac-s1"]:
        assert (out / "runs" / run / "summary.json").is_file()
        assert list((out / "runs" / run / "checkpoints").glob("*.ckpt"))


def test_sweep_on_local_processes(tmp_path):
    out = tmp_path / "sweep"
    r = _sweep(out, "--jobs", "2")
    assert "local processes" in r.stderr
    _check_outputs(out, r.stdout)
    table = (out / "results.md").read_text().split("\n", 1)[1]
    # A second sweep reads the finished runs back: the same table.
    again = _sweep(out, "--jobs", "2")
    assert (out / "results.md").read_text().split("\n", 1)[1] == table
    assert "ites seed 0" in again.stderr


def test_a_lost_run_resumes_from_its_checkpoint(tmp_path):
    import ites
    from ites import sweep

    out = tmp_path / "sweep"
    (run,) = sweep.grid(["HazardReach"], ["ites"], 1, out, steps=960, preset="tiny")
    whole = ites.train(
        "HazardReach", "ites", steps=960, seed=0, preset="tiny", out=tmp_path / "whole", verbose=False
    )
    # A worker lost after the first evaluation: its directory holds a checkpoint, not the whole run.
    ites.train(
        "HazardReach",
        "ites",
        steps=960,
        seed=0,
        preset="tiny",
        out=run.out,
        verbose=False,
        callback=lambda e: False,
    )
    res = sweep.run_one(run)
    assert res["summary"]["digest"] == whole.digest
    assert res["evaluations"] == whole.evaluations


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="Ray is not installed (ITES_PY_RAY=1)")
def test_sweep_on_a_local_ray_head(tmp_path):
    prefix = _loopback_only()
    if prefix is None:
        pytest.skip("no network namespace to keep the Ray head on the loopback interface")
    out = tmp_path / "ray-sweep"
    # The sweep starts a Ray head of its own (bound to 127.0.0.1, in a namespace with no other
    # interface), runs the grid as Ray tasks and shuts the head down; a timeout kills it all.
    r = _sweep(out, "--ray", "local", "--jobs", "2", timeout=600, prefix=prefix)
    assert "on Ray (local)" in r.stderr
    _check_outputs(out, r.stdout)
