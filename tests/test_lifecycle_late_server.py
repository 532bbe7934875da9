"""A late server is not a silent device: the session thread that fell behind catches up
instead of starving the device of setpoints, and a stall of the server's own process is
not taken for a lost device. On real Zenoh device processes (`exotwin device --sim`)."""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time
from collections.abc import Callable

import numpy as np

from server.directory import DeviceDirectory
from server.receiver import ServerStalls
from server.transport import ZenohTransport, free_tcp_port, tcp_endpoint, zenoh_config
from sessions import store
from tests.support import Child, wait_until
from tests.test_lifecycle_live import SETTINGS, live  # noqa: F401  (the fixture)


def test_server_stalls_count_only_the_lateness_of_its_wake_ups():
    now = [0.0]
    stalls = ServerStalls(0.02, clock=lambda: now[0])
    for t in (0.02, 0.041, 0.06):  # on time, give or take a millisecond
        now[0] = t
        stalls.woke()
    assert stalls.total() < 0.002
    now[0] = 0.78  # woke 0.7 s late: the process did not run meanwhile
    stalls.woke()
    assert abs(stalls.total() - 0.7) < 0.002


def test_a_stall_of_the_server_itself_is_not_a_lost_device(spawn, built_fmus):
    """The server's process stopped for a second (SIGSTOP: a machine that gives it no CPU)
    while its device goes on sending: no 'lost'. The device stopped as long: 'lost'."""
    endpoint = tcp_endpoint(free_tcp_port())
    watcher = spawn("-m", "tests.test_lifecycle_late_server", endpoint)
    watcher.expect("listening", 60)
    device = spawn("-m", "server.cli", "device", "--sim", "elbow", "--id", "el-late",
                   "--zenoh-connect", endpoint, "--duration", "300", "--stop-on-stdin-eof")
    status = watcher.expect_event("status", 60)
    while status["samples"] < 500:
        status = watcher.expect_event("status", 60)
    seen: list[dict] = []

    def news(done: Callable[[dict], bool]) -> dict | None:
        doc = json.loads(watcher.expect("{", 60))
        seen.append(doc)
        return doc if done(doc) else None

    _stall(watcher)
    wait_until(lambda: news(lambda d: d["event"] == "status" and d["stalled_s"] >= 0.9 and
                            d["samples"] > status["samples"] + 1500), 60,
               "the watcher to count samples again after its stall")
    assert "lost" not in [d["event"] for d in seen], seen
    _stall(device)
    wait_until(lambda: news(lambda d: d["event"] == "lost"), 60, "the device to be lost")


def _stall(child: Child) -> None:
    os.kill(child.proc.pid, signal.SIGSTOP)
    time.sleep(1.0)  # the stall itself; what follows waits on conditions
    os.kill(child.proc.pid, signal.SIGCONT)


def _watch(endpoint: str) -> None:
    """The helper process: a directory on `endpoint`, printing its events and its
    devices' sample counts as JSON lines until stdin closes."""
    transport = ZenohTransport.open(zenoh_config(listen=[endpoint]))
    directory = DeviceDirectory(transport, check_period_s=0.02, on_event=lambda e: print(
        json.dumps({"event": e.kind, "message": e.message}), flush=True))
    print("listening", flush=True)
    closed = threading.Event()
    threading.Thread(target=lambda: (sys.stdin.read(), closed.set()), daemon=True).start()
    while not closed.wait(0.1):
        statuses = directory.devices()
        assert directory._stalls is not None
        print(json.dumps({"event": "status", "samples": sum(s.samples for s in statuses),
                          "stalled_s": directory._stalls.total()}), flush=True)
    directory.close()
    transport.close()


def test_the_session_thread_keeps_up_with_the_device(live):  # noqa: F811
    """A device applies a command at the start of its next state batch (10 ms) and only
    then acks it; a setpoint and a cue per 10 ms protocol step waited twice that, so the
    session recorded half as fast as the device sent and fell further behind each second
    (30 s behind after a minute: the 'progress stall' of the browser tests). Batches that
    waited are now taken together, with one setpoint and one cue for the latest step."""
    m, device = live
    device("elbow", "el-pace")
    view = m.start_session("el-pace", "P-01", "elbow_assist", SETTINGS, started_by="T")
    wait_until(lambda: m.session("el-pace").samples > 500, 30, "the session to record")
    sent, recorded = m.recent("el-pace").written, m.session("el-pace").samples
    # the session thread is kept from its samples for 0.3 s (as by a slow commit)
    m.call(lambda conn: time.sleep(0.3))
    wait_until(lambda: m.recent("el-pace").written > sent + 5000, 60,
               "five seconds of telemetry from the device")
    device_s = (m.recent("el-pace").written - sent) / 1000
    session_s = (m.session("el-pace").samples - recorded) / 1000
    assert session_s > device_s - 0.5, (device_s, session_s)
    with m.reading() as conn:
        commands = store.list_device_commands(conn, view.session_id)
    ticks = np.array([c.tick for c in commands if c.command == "set_setpoint"])
    after = ticks[ticks > recorded]
    # after the stall the device hears from the session every few batches again
    assert len(after) > 50 and np.median(np.diff(after)) <= 30, np.diff(after)
    m.stop("el-pace", "T")


if __name__ == "__main__":
    _watch(sys.argv[1])
