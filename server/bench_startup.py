"""What a command costs to start (`exotwin bench`, or `python -m server.bench_startup`).

For `exotwin --help` and for one simulated device process (`exotwin device --sim KIND`):
the number of modules in `sys.modules`, the resident memory (VmRSS, MB) and the wall time
to the point where the command has done its job: `--help` printed and exited; the device's
first state batch received here over Zenoh on loopback. A device process is probed while it
runs (SIGUSR1 makes it print its own numbers), so the count is what a running device holds,
lazy imports included. Prints numbers; asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import signal
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
HEAVY = ("viser", "plotly", "matplotlib", "scipy", "pinocchio", "yourdfpy", "trimesh")

# Runs `exotwin ARGS...` in the child exactly as the console script does, with a probe
# that reports this process's numbers: on SIGUSR1 (a running device) or at exit (--help).
_PROBE = f"""
import json, signal, sys
HEAVY = {HEAVY!r}
def numbers():
    with open("/proc/self/status") as f:
        rss_kb = next(int(line.split()[1]) for line in f if line.startswith("VmRSS:"))
    return {{"event": "probe", "modules": len(sys.modules), "rss_mb": rss_kb / 1024,
            "heavy": [m for m in HEAVY if m in sys.modules]}}
probed = []
def on_probe(_signum, _frame):
    probed.append(True)
    print(json.dumps(numbers()), flush=True)
signal.signal(signal.SIGUSR1, on_probe)
from server.cli import main
try:
    code = main(sys.argv[1:])
except SystemExit as exc:
    code = exc.code
if not probed:
    sys.stderr.write(json.dumps(numbers()) + "\\n")
sys.exit(code)
"""


@dataclass
class Startup:
    """One command's start-up: modules loaded, VmRSS (MB), wall time to its job (s)."""

    command: str
    modules: int
    rss_mb: float
    seconds: float
    heavy: list[str]


def _child_env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(REPO), PYTHONUNBUFFERED="1")


def measure_help() -> Startup:
    """`exotwin --help`: wall time of the whole process, numbers at its exit."""
    t0 = time.monotonic()
    done = subprocess.run([sys.executable, "-c", _PROBE, "--help"], capture_output=True,
                          text=True, env=_child_env(), cwd=REPO, check=True)
    seconds = time.monotonic() - t0
    probe = json.loads(done.stderr.strip().splitlines()[-1])
    return Startup("exotwin --help", probe["modules"], probe["rss_mb"], seconds,
                   probe["heavy"])


def measure_device(kind: str = "elbow", timeout_s: float = 60.0) -> Startup:
    """`exotwin device --sim KIND`: wall time from spawning the process to its first state
    batch arriving here; numbers probed once that batch has arrived."""
    from server.protocol import new_opaque_id, state_key
    from server.transport import ZenohTransport, free_tcp_port, tcp_endpoint, zenoh_config

    endpoint = tcp_endpoint(free_tcp_port())
    transport = ZenohTransport.open(zenoh_config(listen=[endpoint]))
    device_id = new_opaque_id("bench")
    first_batch = threading.Event()
    arrived: list[float] = []

    def on_state(_key: str, _payload: bytes) -> None:
        if not arrived:
            arrived.append(time.monotonic())
            first_batch.set()

    sub = transport.subscribe(state_key(device_id), on_state)
    lines: queue.Queue[dict] = queue.Queue()
    t0 = time.monotonic()
    proc = subprocess.Popen(
        [sys.executable, "-c", _PROBE, "device", "--sim", kind, "--id", device_id,
         "--connect", endpoint, "--stop-on-stdin-eof"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=_child_env(), cwd=REPO)

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            if line.startswith("{"):
                lines.put(json.loads(line))

    threading.Thread(target=read, daemon=True).start()
    try:
        if not first_batch.wait(timeout_s):
            raise TimeoutError(f"the {kind} device sent no state within {timeout_s} s")
        proc.send_signal(signal.SIGUSR1)
        deadline = time.monotonic() + timeout_s
        while (probe := lines.get(timeout=max(0.001, deadline - time.monotonic())))[
                "event"] != "probe":
            pass
    finally:
        assert proc.stdin is not None
        proc.stdin.close()
        try:
            proc.wait(10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5.0)
        sub.close()
        transport.close()
    return Startup(f"exotwin device --sim {kind}", probe["modules"], probe["rss_mb"],
                   arrived[0] - t0, probe["heavy"])


def _median(runs: Sequence[Startup]) -> Startup:
    return Startup(runs[0].command, round(statistics.median(r.modules for r in runs)),
                   statistics.median(r.rss_mb for r in runs),
                   statistics.median(r.seconds for r in runs), runs[0].heavy)


def run_startup_bench(repeats: int = 3, kind: str = "elbow") -> list[Startup]:
    """Median of `repeats` runs of `exotwin --help` and of one device process."""
    return [_median([measure_help() for _ in range(repeats)]),
            _median([measure_device(kind) for _ in range(repeats)])]


def format_startup(rows: Sequence[Startup]) -> str:
    lines = ["start-up (median)                modules   RSS MB   seconds  heavy imports"]
    for r in rows:
        lines.append(f"{r.command:32s} {r.modules:7d} {r.rss_mb:8.1f} {r.seconds:9.2f}  "
                     f"{', '.join(r.heavy) or '-'}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m server.bench_startup",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--kind", default="elbow")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    rows = run_startup_bench(args.repeats, args.kind)
    if args.json:
        print(json.dumps([r.__dict__ for r in rows], indent=2))
    else:
        print(format_startup(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
