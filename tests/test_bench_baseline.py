"""The bench's baseline commit is one this repository has, and the one that still had the
Python per-tick loop (the product tree does not)."""

from __future__ import annotations

import subprocess

from sessions.bench_baseline import BASELINE_COMMIT, REPO


def _has(spec: str) -> bool:
    return subprocess.run(["git", "-C", str(REPO), "cat-file", "-e", spec],
                          capture_output=True).returncode == 0


def test_the_baseline_commit_has_the_python_loop_and_the_tree_does_not() -> None:
    assert _has(f"{BASELINE_COMMIT}^{{commit}}"), BASELINE_COMMIT
    # the loop the baseline measures, and the bench functions its child calls
    assert _has(f"{BASELINE_COMMIT}:sessions/simulated/device.py")
    assert _has(f"{BASELINE_COMMIT}:sessions/bench.py")
    assert not (REPO / "sessions" / "simulated" / "device.py").exists()
