"""Telemetry benchmark: latency, loss and how many simulated devices one host keeps paced.

Prints numbers, asserts nothing. Every device runs in its own process (or, for the
threads variant, several in one process) and publishes over Zenoh on 127.0.0.1 to this
process, which records like the server does (DeviceDirectory → StateReceiver).

    python -m server.bench_telemetry --seconds 60     # latency 60 s, loss 60 s, capacity
    python -m server.bench_telemetry                  # latency 60 s, loss 600 s, capacity
    python -m server.bench_telemetry --quick          # a few seconds each

Measured:
- **latency**, one device at 1 kHz, batches of 10: *transport* latency = arrival in the
  server's callback − the device's call to publish (same machine, same CLOCK_MONOTONIC);
  *sample age* = arrival − the time the tick that computed the batch's newest sample was
  due on the device's absolute grid t0 + k·dt (adds the control loop's lateness, the tick
  itself and the hand-off to the publisher thread; a batch's oldest sample is 9 ms older).
- **loss**, N devices (3) for a duration: samples the devices published after the
  server's baseline and the server did not accept (gaps and the tail), per device.
- **fleet**: N device processes (20) streaming at once for a duration: the worst device's
  missed batch deadlines, samples lost, the age of each batch's newest sample when it
  reaches the server (arrival − the end of that sample's period on the device's grid),
  and each device process's CPU share of one core.
- **capacity**: N simulated devices on this host, in N processes and as N threads of one
  process; per N the share of ticks whose sample was ready after the end of their period
  (missed deadlines), later than 1 ms and later than 10 ms (one batch). The criterion is
  < 0.1 % missed. The floor is this host's timer: `timer_floor` measures how late a bare
  sleep loop wakes at 1 kHz.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fmus.devices import KINDS
from server.precise_sleep import sleep_until, tighten_timer_slack
from server.protocol import state_key
from server.transport import ZenohTransport, free_tcp_port, tcp_endpoint, zenoh_config
from sessions.output_file import make_files_private

REPO = Path(__file__).resolve().parents[1]
DEFAULT_KIND = "elbow"
REAL_TIME_CRITERION = 1e-3  # < 0.1 % missed deadlines
_SEQ = struct.Struct("<Q")
TAIL_WAIT_S = 30.0  # after the devices stop, how long the last published samples may take


# --------------------------------------------------------------------------- results


@dataclass
class Percentiles:
    n: int
    p50_ms: float
    p99_ms: float
    max_ms: float

    @classmethod
    def of(cls, seconds: np.ndarray) -> Percentiles:
        if len(seconds) == 0:
            return cls(0, float("nan"), float("nan"), float("nan"))
        ms = np.asarray(seconds) * 1e3
        return cls(len(ms), float(np.percentile(ms, 50)), float(np.percentile(ms, 99)),
                   float(ms.max()))


@dataclass
class LatencyResult:
    seconds: float
    kind: str
    transport: Percentiles  # publish call → server callback
    sample_age: Percentiles  # due time of the newest sample's tick → server callback
    device: dict[str, Any]  # the device's HostStats
    ack: Percentiles  # a therapist's change: command sent → the device's ack received


@dataclass
class LossResult:
    seconds: float
    n_devices: int
    per_device: list[dict[str, Any]] = field(default_factory=list)

    @property
    def lost(self) -> int:
        return sum(d["lost"] for d in self.per_device)

    @property
    def expected(self) -> int:
        return sum(d["expected"] for d in self.per_device)


@dataclass
class CapacityPoint:
    mode: str  # "processes" or "threads"
    n_devices: int
    seconds: float
    missed_fraction: float  # worst device
    later_than_1ms_fraction: float  # worst device
    later_than_10ms_fraction: float  # worst device
    max_overrun_ms: float
    resyncs: int

    @property
    def real_time(self) -> bool:
        return self.missed_fraction < REAL_TIME_CRITERION


# --------------------------------------------------------------------------- device roles


class _TimedTransport:
    """A ZenohTransport that notes when each state batch went to `publish`."""

    def __init__(self, inner: ZenohTransport) -> None:
        self.inner = inner
        self.published: list[tuple[int, float]] = []  # (last seq of the batch, monotonic)
        self.last_published: dict[str, int] = {}  # state key → last seq published

    def publish(self, key: str, payload: bytes) -> None:
        if key.endswith("/state"):
            n = struct.unpack_from("<H", payload, 10)[0]
            stride = (len(payload) - 16) // n
            last_seq = _SEQ.unpack_from(payload, 16 + (n - 1) * stride)[0]
            self.published.append((last_seq, time.monotonic()))
            self.inner.publish(key, payload)
            self.last_published[key] = last_seq  # once the put returned
            return
        self.inner.publish(key, payload)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


def _role_devices(args: argparse.Namespace) -> int:
    """Child process: `--count` devices (threads of this process), then one JSON line each."""
    from server.device_host import DeviceHost, make_device

    transport = ZenohTransport.open(zenoh_config(connect=[args.connect]))
    timed = _TimedTransport(transport)
    hosts = [DeviceHost(make_device(args.kind), f"{args.id}-{i}", timed)
             for i in range(args.count)]
    for host in hosts:
        host.open()
    print(json.dumps({"event": "ready"}), flush=True)
    if args.go_file:  # a fleet starts streaming together, once every process is up
        while not Path(args.go_file).exists():
            time.sleep(0.01)
    threads = [threading.Thread(target=h.run, args=(args.seconds,)) for h in hosts]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    for host in hosts:
        host.close()
    if args.timestamps:
        np.save(args.timestamps, np.array(timed.published, dtype=float))
    for host in hosts:
        print(json.dumps({"event": "stopped", "device_id": host.device_id,
                          "t0_monotonic": host.t0_monotonic, "stats": host.stats.as_dict(),
                          "last_published_seq": timed.last_published.get(
                              state_key(host.device_id), 0)}), flush=True)
    transport.close()
    return 0


class _Child:
    def __init__(self, argv: list[str]) -> None:
        env = dict(os.environ, PYTHONPATH=str(REPO), PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen([sys.executable, "-m", "server.bench_telemetry", *argv],
                                     stdout=subprocess.PIPE, text=True, env=env, cwd=REPO)
        self.lines: queue.Queue[dict] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            if line.startswith("{"):
                self.lines.put(json.loads(line))

    def expect(self, event: str, timeout_s: float) -> dict:
        deadline = time.monotonic() + timeout_s
        while True:
            doc = self.lines.get(timeout=max(0.001, deadline - time.monotonic()))
            if doc.get("event") == event:
                return doc

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(timeout=5)


def _spawn(endpoint: str, prefix: str, count: int, seconds: float, kind: str,
           timestamps: str | None = None, go_file: str | None = None) -> _Child:
    argv = ["--role", "devices", "--connect", endpoint, "--id", prefix, "--count", str(count),
            "--seconds", str(seconds), "--kind", kind]
    if timestamps:
        argv += ["--timestamps", timestamps]
    if go_file:
        argv += ["--go-file", go_file]
    return _Child(argv)


class _Server:
    """This process as the server: a directory recording arrival times per batch."""

    def __init__(self) -> None:
        from server.directory import DeviceDirectory

        self.endpoint = tcp_endpoint(free_tcp_port())
        self.transport = ZenohTransport.open(zenoh_config(listen=[self.endpoint]))
        self.arrivals: dict[str, list[tuple[int, int, float]]] = {}
        self.received: dict[str, int] = {}
        self.gaps: dict[str, int] = {}
        self.missing: dict[str, int] = {}
        # counted here: a device's receiver leaves the directory with the device
        self.directory = DeviceDirectory(self.transport, on_samples=self._on_samples,
                                         on_event=self._on_event, check_period_s=0.02)

    def _on_samples(self, device_id: str, samples: np.ndarray) -> None:
        now = time.monotonic()
        self.arrivals.setdefault(device_id, []).append(
            (int(samples["seq"][0]), int(samples["seq"][-1]), now))
        self.received[device_id] = self.received.get(device_id, 0) + len(samples)

    def _on_event(self, event: Any) -> None:
        if event.kind == "gap" and event.receiver_event is not None:
            self.gaps[event.device_id] = self.gaps.get(event.device_id, 0) + 1
            self.missing[event.device_id] = (self.missing.get(event.device_id, 0)
                                             + event.receiver_event.count)

    def wait_for(self, device_ids: Sequence[str], timeout_s: float = 20.0) -> None:
        for device_id in device_ids:
            self.directory.wait_for(device_id, timeout_s)

    def last_received(self, device_id: str) -> int:
        arrivals = self.arrivals.get(device_id)
        return arrivals[-1][1] if arrivals else 0

    def await_tail(self, published: dict[str, int], timeout_s: float | None = None) -> None:
        """Until every device's last published sample arrived (what is still missing after
        `timeout_s` is lost): a loaded machine delivers the last batches late, and a
        sample still on its way is not a lost one."""
        deadline = time.monotonic() + (TAIL_WAIT_S if timeout_s is None else timeout_s)
        while any(self.last_received(d) < seq for d, seq in published.items()):
            if time.monotonic() > deadline:
                return
            time.sleep(0.01)

    def losses(self, device_id: str, last_published: int) -> dict[str, int]:
        """The samples a device published from the server's first arrival on (`expected`;
        earlier ones went out before the server listened, and samples it never published
        were never due); `lost`: the seq gaps at the receiver, samples missing between
        ones that arrived; `tail_missing`: published after the last one that arrived and
        not there when the wait for the tail ended (late behind a backlog, or lost: the
        server cannot tell which)."""
        arrivals = self.arrivals.get(device_id, [])
        baseline = arrivals[0][0] if arrivals else 1
        last = self.last_received(device_id)
        received = self.received.get(device_id, 0)
        return {"expected": max(0, last_published - baseline + 1), "received": received,
                "lost": max(0, last - baseline + 1) - received if arrivals else 0,
                "gaps": self.gaps.get(device_id, 0),
                "missing_in_gaps": self.missing.get(device_id, 0),
                "tail_missing": max(0, last_published - last)}

    def close(self) -> None:
        self.directory.close()
        self.transport.close()


# --------------------------------------------------------------------------- measurements


def timer_floor(seconds: float = 3.0, dt: float = 1e-3) -> Percentiles:
    """How late a bare sleep loop on absolute 1 kHz deadlines wakes on this host (the
    device's own sleep, server/precise_sleep.py)."""
    n = round(seconds / dt)
    late = np.empty(n)
    tighten_timer_slack()
    t0 = time.monotonic()
    for k in range(n):
        deadline = t0 + k * dt
        sleep_until(deadline)
        late[k] = time.monotonic() - deadline
    return Percentiles.of(late)


def measure_latency(seconds: float = 60.0, kind: str = DEFAULT_KIND) -> LatencyResult:
    """Device → server latency of one simulated device at 1 kHz over `seconds`."""
    server = _Server()
    with tempfile.TemporaryDirectory() as tmp:
        stamps = str(Path(tmp) / "published.npy")
        child = _spawn(server.endpoint, "lat", 1, seconds, kind, stamps)
        changes: list[float] = []
        done = threading.Event()
        try:
            child.expect("ready", 30)
            server.wait_for(["lat-0"])
            sender = threading.Thread(target=_therapist_changes,
                                      args=(server.directory.wait_for("lat-0"),
                                            seconds - 1.0, done, changes), daemon=True)
            sender.start()
            stopped = child.expect("stopped", seconds + 60)
            done.set()
            sender.join(timeout=30)
            child.proc.wait(timeout=30)
            published = np.load(stamps)
            server.await_tail({"lat-0": int(published[-1, 0]) if len(published) else 0})
        finally:
            done.set()
            child.kill()
            server.close()
    arrivals = np.array(server.arrivals.get("lat-0", []), dtype=float).reshape(-1, 3)
    sent = dict(zip(published[:, 0].astype(np.int64), published[:, 1], strict=True))
    transport = [t - sent[int(last)] for _, last, t in arrivals if int(last) in sent]
    t0, dt = stopped["t0_monotonic"], 1e-3
    # sample `seq` comes from tick seq − 1 of the run, due to start at t0 + (seq − 1)·dt
    age = arrivals[:, 2] - (t0 + (arrivals[:, 1] - 1) * dt)
    return LatencyResult(seconds, kind, Percentiles.of(np.array(transport)),
                         Percentiles.of(age), stopped["stats"], Percentiles.of(np.array(changes)))


CHANGE_EVERY_S = 0.05  # a therapist's assist-gain change every 50 ms during the latency run


def _therapist_changes(remote: Any, seconds: float, done: threading.Event,
                       latencies: list[float]) -> None:
    """Assist-gain changes to joint 0, alternating 30 % and 60 %, for `seconds` (the
    device's run ends after that): the time from sending each to receiving its ack."""
    end = time.monotonic() + seconds
    gain = 0.3
    while not done.is_set() and time.monotonic() < end:
        sent = time.monotonic()
        if remote.set_assist_gain(0, gain).accepted:
            latencies.append(time.monotonic() - sent)
        gain = 0.9 - gain
        done.wait(CHANGE_EVERY_S)


def measure_loss(n_devices: int = 3, seconds: float = 600.0, kind: str = DEFAULT_KIND
                 ) -> LossResult:
    """Samples lost between `n_devices` device processes and the server over `seconds`."""
    server = _Server()
    children = [_spawn(server.endpoint, f"loss{i}", 1, seconds, kind) for i in range(n_devices)]
    ids = [f"loss{i}-0" for i in range(n_devices)]
    try:
        for child in children:
            child.expect("ready", 30)
        server.wait_for(ids)
        final = [child.expect("stopped", seconds + 60) for child in children]
        published = {d: doc["last_published_seq"] for d, doc in zip(ids, final, strict=True)}
        server.await_tail(published)
        result = LossResult(seconds, n_devices)
        for device_id, doc in zip(ids, final, strict=True):
            result.per_device.append({
                "device_id": device_id, **server.losses(device_id, published[device_id]),
                "device_batches_dropped": doc["stats"]["batches_dropped"],
                "device_missed_fraction": doc["stats"]["missed_fraction"],
            })
        return result
    finally:
        for child in children:
            child.kill()
        server.close()


@dataclass
class FleetResult:
    seconds: float
    n_devices: int
    missed_fraction: float  # worst device's share of late batches
    lost: int  # seq gaps at the receiver
    expected: int
    batch_age: Percentiles  # all devices' batches
    cpu_share_mean: float  # of one core, per device process
    cpu_share_max: float
    resyncs: int
    tail_missing: int = 0  # published, not arrived when the wait for the tail ended


def measure_fleet(n_devices: int = 20, seconds: float = 600.0, kind: str = DEFAULT_KIND
                  ) -> FleetResult:
    """`n_devices` device processes streaming to this process at once for `seconds` (they
    start together once every one is up)."""
    server = _Server()
    folder = tempfile.mkdtemp(prefix="exotwin-fleet-")
    go = Path(folder) / "go"
    children = [_spawn(server.endpoint, f"fleet{i}", 1, seconds, kind, go_file=str(go))
                for i in range(n_devices)]
    ids = [f"fleet{i}-0" for i in range(n_devices)]
    try:
        for child in children:
            child.expect("ready", 600)
        server.wait_for(ids, 120.0)
        go.touch()
        final = [child.expect("stopped", seconds + 300) for child in children]
        published = {d: doc["last_published_seq"] for d, doc in zip(ids, final, strict=True)}
        server.await_tail(published)
    finally:
        for child in children:
            child.kill()
        server.close()
        go.unlink(missing_ok=True)
        os.rmdir(folder)
    lost = expected = tail = 0
    ages = []
    for device_id, doc in zip(ids, final, strict=True):
        counted = server.losses(device_id, published[device_id])
        expected += counted["expected"]
        lost += counted["lost"]
        tail += counted["tail_missing"]
        arrivals = np.array(server.arrivals.get(device_id, []), dtype=float).reshape(-1, 3)
        # sample `seq` ends its period at t0 + seq·dt on the device's grid
        ages.append(arrivals[:, 2] - (doc["t0_monotonic"] + arrivals[:, 1] * 1e-3))
    stats = [doc["stats"] for doc in final]
    shares = [d["cpu_share"] for d in stats]
    return FleetResult(seconds, n_devices, max(d["missed_fraction"] for d in stats), lost,
                       expected, Percentiles.of(np.concatenate(ages)),
                       float(np.mean(shares)), max(shares), sum(d["resyncs"] for d in stats),
                       tail)


def report_fleet(fleet: FleetResult, kind: str) -> list[str]:
    return [
        f"fleet, {fleet.n_devices} {kind} device processes for {fleet.seconds:g} s: worst "
        f"device missed {100 * fleet.missed_fraction:.3f} % of batch deadlines (target "
        f"< 0.1 %), {fleet.lost} of {fleet.expected} published samples lost (seq gaps at "
        f"the receiver), {fleet.tail_missing} not arrived {TAIL_WAIT_S:g} s after the end "
        f"(the tail behind the server's backlog), {fleet.resyncs} resyncs",
        f"  batch age at the server (newest sample's period end → callback): "
        f"{_fmt(fleet.batch_age)} (target p99 < 5 ms)",
        f"  CPU per device process: mean {100 * fleet.cpu_share_mean:.1f} %, max "
        f"{100 * fleet.cpu_share_max:.1f} % of one core (target ≤ 3 %)",
    ]


def measure_capacity(counts: Sequence[int] = (1, 2, 3, 4, 6, 8), seconds: float = 20.0,
                     mode: str = "processes", kind: str = DEFAULT_KIND,
                     stop_after_failures: int = 2) -> list[CapacityPoint]:
    """Per device count, how well the devices keep their 1 kHz deadlines on this host while
    streaming to a server in this process. Stops after `stop_after_failures` counts in a
    row miss the criterion."""
    points: list[CapacityPoint] = []
    failures = 0
    for n in counts:
        server = _Server()
        if mode == "processes":
            children = [_spawn(server.endpoint, f"cap{i}", 1, seconds, kind) for i in range(n)]
            ids = [f"cap{i}-0" for i in range(n)]
        elif mode == "threads":
            children = [_spawn(server.endpoint, "cap", n, seconds, kind)]
            ids = [f"cap-{i}" for i in range(n)]
        else:
            raise ValueError(f"mode must be processes or threads, not {mode!r}")
        try:
            for child in children:
                child.expect("ready", 60)
            server.wait_for(ids)
            docs = []
            for child in children:
                for _ in range(n if mode == "threads" else 1):
                    docs.append(child.expect("stopped", seconds + 60)["stats"])
        finally:
            for child in children:
                child.kill()
            server.close()
        point = CapacityPoint(
            mode, n, seconds,
            max(d["missed_fraction"] for d in docs),
            max(d["later_than_1ms_fraction"] for d in docs),
            max(d["later_than_10ms_fraction"] for d in docs),
            max(d["max_overrun_s"] for d in docs) * 1e3,
            sum(d["resyncs"] for d in docs),
        )
        points.append(point)
        failures = 0 if point.later_than_10ms_fraction < REAL_TIME_CRITERION else failures + 1
        if failures >= stop_after_failures:
            break
    return points


def devices_held(points: Sequence[CapacityPoint], attribute: str = "missed_fraction") -> int:
    """The largest device count whose worst device stayed under 0.1 % by `attribute`
    (and every smaller count did too); 0 if even one device did not."""
    held = 0
    for p in sorted(points, key=lambda p: p.n_devices):
        if getattr(p, attribute) >= REAL_TIME_CRITERION:
            break
        held = p.n_devices
    return held


# --------------------------------------------------------------------------- report


def load_average() -> str:
    """The machine's 1-minute load average now: what every timing here depends on."""
    return f"load {os.getloadavg()[0]:.1f}"


def _fmt(p: Percentiles) -> str:
    return f"p50 {p.p50_ms:.3f} ms, p99 {p.p99_ms:.3f} ms, max {p.max_ms:.2f} ms (n={p.n})"


def run(latency_s: float, loss_s: float, n_devices: int, capacity_s: float,
        counts: Sequence[int], kind: str = DEFAULT_KIND,
        emit: Callable[[str], None] | None = None, fleet: tuple[int, float] = (20, 600.0)
        ) -> dict[str, Any]:
    """Everything, reported line by line to `emit` (print) as it completes; returns the
    numbers."""
    say = emit or _print_now

    out: dict[str, Any] = {}
    floor = timer_floor(3.0)
    out["timer_floor"] = asdict(floor)
    say(f"timer floor (bare sleep loop at 1 kHz, wake-up lateness): {_fmt(floor)} "
        f"[{load_average()}]")

    lat = measure_latency(latency_s, kind)
    out["latency"] = asdict(lat)
    say(f"latency, 1 {kind} device at 1 kHz for {latency_s:g} s [{load_average()}]:")
    say(f"  transport (publish → server callback): {_fmt(lat.transport)}")
    say(f"  sample age (newest sample's tick due → server): {_fmt(lat.sample_age)}")
    say(f"  device: {lat.device['ticks']} ticks, missed deadlines "
        f"{100 * lat.device['missed_fraction']:.2f} %; CPU {100 * lat.device['cpu_share']:.2f} %"
        " of one core for the whole device process (target ≤ 3 %)")
    say(f"  a therapist's change (assist gain; command sent → device ack received): "
        f"{_fmt(lat.ack)}")

    loss = measure_loss(n_devices, loss_s, kind)
    out["loss"] = {"seconds": loss_s, "n_devices": n_devices, "lost": loss.lost,
                   "expected": loss.expected, "per_device": loss.per_device}
    say(f"loss, {n_devices} devices for {loss_s:g} s: {loss.lost} of {loss.expected} "
        f"published samples lost (seq gaps at the receiver) [{load_average()}]")
    for d in loss.per_device:
        say(f"  {d['device_id']}: {d['received']}/{d['expected']} received, {d['gaps']} gaps "
            f"({d['missing_in_gaps']} samples), tail missing {d['tail_missing']}, device "
            f"missed {100 * d['device_missed_fraction']:.2f} %")

    fleet_result = measure_fleet(fleet[0], fleet[1], kind)
    out["fleet"] = asdict(fleet_result)
    lines = report_fleet(fleet_result, kind)
    lines[0] += f" [{load_average()}]"
    for line in lines:
        say(line)

    for mode in ("processes", "threads"):
        points = measure_capacity(counts, capacity_s, mode, kind)
        out[f"capacity_{mode}"] = [asdict(p) for p in points]
        say(f"capacity, {kind} devices as {mode}, {capacity_s:g} s each "
            f"(worst device: missed / >1 ms late / >10 ms late, max overrun) "
            f"[{load_average()}]:")
        for p in points:
            say(f"  {p.n_devices:2d}: {100 * p.missed_fraction:6.2f} % / "
                f"{100 * p.later_than_1ms_fraction:6.2f} % / "
                f"{100 * p.later_than_10ms_fraction:6.3f} %, {p.max_overrun_ms:7.2f} ms"
                + (f", {p.resyncs} resyncs" if p.resyncs else ""))
        held = {a: devices_held(points, a) for a in (
            "missed_fraction", "later_than_1ms_fraction", "later_than_10ms_fraction")}
        out[f"held_{mode}"] = held
        say(f"  held with < 0.1 %: {held['missed_fraction']} (missed deadline), "
            f"{held['later_than_1ms_fraction']} (> 1 ms late), "
            f"{held['later_than_10ms_fraction']} (> 10 ms late)")
    return out


def _print_now(line: str) -> None:
    sys.stdout.write(line + "\n")
    sys.stdout.flush()


def run_quick_telemetry_bench(seconds: float = 10.0, kind: str = DEFAULT_KIND,
                              fleet_s: float = 30.0, fleet_devices: int = 20,
                              emit: Callable[[str], None] | None = None) -> None:
    """For `exotwin bench`: latency (with a device process's CPU share and the ack of a
    therapist's change) and loss (3 devices) for `seconds` each, the fleet of
    `fleet_devices` for `fleet_s`, capacity for 1, 2 and 4 devices at 5 s each; each line
    to `emit` as it is measured."""
    run(seconds, seconds, 3, 5.0, (1, 2, 4), kind, emit=emit, fleet=(fleet_devices, fleet_s))


def main(argv: Sequence[str] | None = None) -> int:
    make_files_private()  # its --json report, as the exotwin commands do
    parser = argparse.ArgumentParser(prog="python -m server.bench_telemetry",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=None,
                        help="duration of the latency and loss runs (default 60 and 600 s)")
    parser.add_argument("--quick", action="store_true", help="a few seconds per measurement")
    parser.add_argument("--devices", type=int, default=3, help="devices in the loss run")
    parser.add_argument("--capacity-seconds", type=float, default=None)
    parser.add_argument("--max-devices", type=int, default=8)
    parser.add_argument("--fleet", type=int, default=20, help="devices in the fleet run")
    parser.add_argument("--fleet-minutes", type=float, default=None,
                        help="duration of the fleet run (default 10 min, --quick 10 s)")
    parser.add_argument("--kind", default=DEFAULT_KIND,
                        choices=KINDS)
    parser.add_argument("--json", metavar="PATH", help="also write the numbers here")
    # child roles (internal)
    parser.add_argument("--role", choices=("devices",), help=argparse.SUPPRESS)
    parser.add_argument("--connect", help=argparse.SUPPRESS)
    parser.add_argument("--id", help=argparse.SUPPRESS)
    parser.add_argument("--count", type=int, default=1, help=argparse.SUPPRESS)
    parser.add_argument("--timestamps", help=argparse.SUPPRESS)
    parser.add_argument("--go-file", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.role == "devices":
        return _role_devices(args)
    if args.quick:
        latency_s = loss_s = args.seconds or 5.0
        capacity_s = args.capacity_seconds or 5.0
        counts = [n for n in (1, 2, 4) if n <= args.max_devices]
    else:
        latency_s = args.seconds or 60.0
        loss_s = args.seconds or 600.0
        capacity_s = args.capacity_seconds or 20.0
        counts = [n for n in (1, 2, 3, 4, 6, 8, 10, 12, 16) if n <= args.max_devices]
    fleet_s = 60.0 * args.fleet_minutes if args.fleet_minutes else (
        10.0 if args.quick else 600.0)
    out = run(latency_s, loss_s, args.devices, capacity_s, counts, args.kind,
              fleet=(args.fleet, fleet_s))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
