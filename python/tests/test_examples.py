"""examples/python/safety_gymnasium.py: a short run on the real safety-gymnasium, when it is
installed (it pins old gymnasium and numpy: a venv of its own, see docs/python.md)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "python" / "safety_gymnasium.py"


@pytest.mark.skipif(
    importlib.util.find_spec("safety_gymnasium") is None, reason="safety-gymnasium is not installed"
)
def test_safety_gymnasium_host_trains_for_a_short_budget(tmp_path):
    cmd = [sys.executable, str(EXAMPLE), "--steps", "1500", "--eval-every", "1000", "--eval-episodes", "1"]
    r = subprocess.run([*cmd, "--out", str(tmp_path)], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    assert "on SafetyPointGoal1-v0" in r.stdout and "done: 1500 steps" in r.stdout
    assert (tmp_path / "policy.itp").is_file() and (tmp_path / "final.ckpt").is_file()
    import ites

    agent = ites.Agent.from_checkpoint(tmp_path / "final.ckpt")
    assert agent.total_steps == 1500 and agent.config.task.obs_dim == 30
