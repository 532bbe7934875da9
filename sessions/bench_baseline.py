"""The Python per-tick device loop that the virtual-device FMUs replaced, measured for
`exotwin bench` from the last commit that had it.

The product tree keeps one implementation of each online algorithm (the C firmware), so
the old loop is not imported here: `python_loop_factors` exports `BASELINE_COMMIT` with
`git archive` into a temporary folder, builds that commit's FMUs there and runs that
commit's own bench functions in a child interpreter (this one's packages, that tree's
code): a headless session per kind, then the Python loop replaying its commands. The
numbers are measured in the same run and on the same machine as the rest of the bench.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# The last commit whose bench ran the Python loop; its loop (sessions/simulated/device.py,
# the supervisor and the patient of sessions/) is the one removed in 10614dc, unchanged.
BASELINE_COMMIT = "96d2a83e2f52d1578fc99aa781a88abc29fd2548"
BASELINE_LABEL = "Python per-tick loop (baseline)"  # its row in that commit's bench

# Run in the exported tree: its FMUs, then per kind its headless session and its replay
# of that session's commands on the Python loop. Prints {kind: [wall ×, CPU ×]}.
_CHILD = """
import json, sys
from pathlib import Path
from fmus.build import build_all
from fmus.devices import DEVICES
from sessions.bench import device_loop_factors, headless_factor
quick, folder, out = sys.argv[1] == "1", Path(sys.argv[2]), {}
build_all()
for kind, spec in DEVICES.items():
    if spec.bench_session is None:
        continue
    protocol, settings = spec.bench_session[0], dict(spec.bench_session[1])
    if quick:
        settings["reps"] = 1
    session_id = headless_factor(kind, protocol, settings, folder)[3]
    out[kind] = device_loop_factors(kind, session_id, folder)[sys.argv[3]]
print(json.dumps(out))
"""


class BaselineUnavailable(RuntimeError):
    """The old loop could not be measured here (no git checkout, a failed build)."""


def python_loop_factors(quick: bool = False) -> dict[str, tuple[float, float]]:
    """Real-time factors (wall, CPU) of the Python per-tick loop at BASELINE_COMMIT, per
    device kind, replaying a headless session of that commit's bench settings."""
    with tempfile.TemporaryDirectory(prefix="exotwin-baseline-") as tmp:
        tree, work = Path(tmp) / "tree", Path(tmp) / "work"
        tree.mkdir()
        work.mkdir()
        archive = subprocess.run(["git", "-C", str(REPO), "archive", BASELINE_COMMIT],
                                 capture_output=True)
        if archive.returncode != 0:
            raise BaselineUnavailable(f"git archive {BASELINE_COMMIT[:10]} failed: "
                                      f"{archive.stderr.decode(errors='replace').strip()}")
        subprocess.run(["tar", "-x", "-C", str(tree)], input=archive.stdout, check=True)
        env = os.environ | {"PYTHONPATH": str(tree), "EXOTWIN_FMU_DIR": str(tree / "fmus-built")}
        child = subprocess.run([sys.executable, "-c", _CHILD, "1" if quick else "0", str(work),
                                BASELINE_LABEL], cwd=tree, env=env, capture_output=True,
                               text=True)
        if child.returncode != 0:
            last = (child.stderr.strip().splitlines() or ["no message"])[-1]
            raise BaselineUnavailable(f"the baseline at {BASELINE_COMMIT[:10]} failed: {last}")
        measured = json.loads(child.stdout.strip().splitlines()[-1])
    return {kind: (float(wall), float(cpu)) for kind, (wall, cpu) in measured.items()}
