"""Headless performance, measured side by side (`exotwin bench`).

Prints numbers; asserts nothing. Every number is a real-time factor per CPU second of
this process and per wall second, with the load average when it was measured. For each
device, on the same FMU and the same protocol:
  - our headless session: the virtual-device FMU (firmware and wearer in C, one
    fmi3DoStep per 10-tick batch) with the protocol and SQLite recording in the loop;
  - the device loop alone, replaying that session's command timeline;
  - the Python per-tick loop the virtual-device FMUs replaced, measured from the last
    commit that had it (sessions/bench_baseline.py);
  - the same plant and controller the way a researcher would write them without this
    project, where the kind has them: a loop calling `fmpy.simulate_fmu` once per tick,
    and SciPy `solve_ivp` on the model equations between control ticks (slow, so they
    run a shorter simulated time);
  - the bare plant FMU integrating the session's time in one fmi3DoStep (the floor: C
    integration, no control);
  - the replay of the recorded session;
  - the what-if preview of that session with another k_g, on the patient's model
    identified from it where the fit takes seconds (PREVIEW_FITTED; untimed), the
    preview timed whole.
Modules a running server has loaded (Pinocchio) are imported before the first run.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import os
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from fmus import elbow as elbow_model
from fmus.build import fmu_path
from fmus.devices import DEVICES
from sessions import store
from sessions.bench_baseline import BASELINE_COMMIT, BaselineUnavailable, python_loop_factors
from sessions.headless import run_headless
from sessions.plant import Plant
from sessions.protocols import protocol_class
from sessions.replay import rebuild_device, replay_commands, replay_session
from sessions.telemetry import read_telemetry


@dataclass
class Row:
    """One measurement: a real-time factor (× real time) per CPU second of this process
    and per wall second, with the machine's 1-minute load average when it was taken
    (on a shared machine the CPU figure is the steadier one)."""

    what: str
    per_cpu: float
    per_wall: float
    note: str = ""
    load: float = dataclasses.field(default_factory=lambda: os.getloadavg()[0])


def factor_row(what: str, simulated_s: float, wall_s: float, cpu_s: float, note: str = ""
               ) -> Row:
    return Row(what, simulated_s / cpu_s, simulated_s / wall_s, note)


class Clock:
    """Wall and CPU time of this process since it was made (s)."""

    def __init__(self) -> None:
        self.wall, self.cpu = time.perf_counter(), time.process_time()

    def spent(self) -> tuple[float, float]:
        return time.perf_counter() - self.wall, time.process_time() - self.cpu


def _patient(conn: object) -> str:
    store.add_patient(conn, "BENCH-01", body_mass_kg=70.0, height_m=1.75, sex="male")
    return "BENCH-01"


def headless_factor(kind: str, protocol: str, settings: dict, folder: Path
                    ) -> tuple[float, float, float, int]:
    """(simulated s, wall s, CPU s of this process, session id) of one headless session.
    On a shared machine the CPU time is the steadier measure of what a run costs."""
    conn = store.open_store(folder / f"{kind}.sqlite")
    patient = _patient(conn)
    start, cpu = time.perf_counter(), time.process_time()
    runner = run_headless(conn, kind, protocol, patient, settings, seed=1)
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    conn.close()
    return runner.tick / 1000.0, wall, cpu, runner.session_id


FLOOR = "bare plant FMU, C integration (floor)"
DEVICE_LOOP = "virtual-device FMU alone (firmware and wearer in C)"


def device_loop_factors(kind: str, session_id: int, folder: Path
                        ) -> dict[str, tuple[float, float]]:
    """Real-time factors (wall, CPU) of the device loop alone, replaying a stored
    session's command timeline: the kind's simulated device and the bare plant FMU's C
    integration of the same simulated time (one fmi3DoStep)."""
    conn = store.open_store(folder / f"{kind}.sqlite")
    session = store.get_session(conn, session_id)
    commands = store.list_device_commands(conn, session_id)
    n = len(read_telemetry(conn, session_id).ticks)
    conn.close()
    model = session.model
    out = {}
    devices = {DEVICE_LOOP: rebuild_device(model)}
    seconds = n / 1000.0

    def factors(start: float, cpu: float) -> tuple[float, float]:
        return (seconds / (time.perf_counter() - start), seconds / (time.process_time() - cpu))

    for label, dev in devices.items():
        start, cpu = time.perf_counter(), time.process_time()
        replay_commands(dev, commands, n, lambda _tick, _row: True)
        out[label] = factors(start, cpu)
        dev.close()
    plant = Plant(kind, devices[DEVICE_LOOP].parameters, (), (), step=seconds)
    start, cpu = time.perf_counter(), time.process_time()
    plant.advance()
    out[FLOOR] = factors(start, cpu)
    plant.close()
    return out


# ---------------------------------------------------------------- baselines (elbow)


def _elbow_law(theta: float, omega: float, target: float, rate: float, p: object,
               gain: float) -> tuple[float, float]:
    """Voltage of the device's assist law and the patient's torque: a plain
    PD patient and the k_g gravity share, as a researcher would write it."""
    static = p.static_moment * math.cos(theta)
    per_volt = p.gear_ratio * p.torque_constant / p.armature_resistance
    volts = gain * static / per_volt + p.back_emf_constant * p.gear_ratio * omega
    human = static * (1 - gain) + 3.0 * (target - theta) + 0.8 * (rate - omega)
    return max(-45.0, min(45.0, volts)), human


def scipy_elbow(seconds: float) -> tuple[float, float]:
    """(wall s, CPU s) of `seconds` simulated: solve_ivp between 1 kHz ticks."""
    p = elbow_model.default_parameters()
    inertia = p.load_inertia + p.reflected_rotor_inertia
    n = p.gear_ratio

    def rhs(_t: float, x: np.ndarray, volts: float, human: float) -> list[float]:
        current = (volts - p.back_emf_constant * n * x[1]) / p.armature_resistance
        torque = n * p.torque_constant * current - p.static_moment * math.cos(x[0]) + human
        return [x[1], torque / inertia]

    x = np.array([p.angle_start, 0.0])
    clock = Clock()
    for k in range(int(seconds * 1000)):
        t = k * 1e-3
        target = 1.0 + 0.5 * math.sin(2 * math.pi * t / 3)
        volts, human = _elbow_law(x[0], x[1], target, 0.0, p, 0.5)
        sol = solve_ivp(rhs, (t, t + 1e-3), x, args=(volts, human), rtol=1e-8, atol=1e-10)
        x = sol.y[:, -1]
    return clock.spent()


def simulate_fmu_elbow(seconds: float) -> tuple[float, float]:
    """(wall s, CPU s) of `seconds` simulated: one simulate_fmu call per tick, the state
    carried over through the start values."""
    from fmpy import simulate_fmu

    p = elbow_model.default_parameters()
    path = str(fmu_path(elbow_model.MODEL_NAME))
    theta, omega = p.angle_start, 0.0
    clock = Clock()
    for k in range(int(seconds * 1000)):
        t = k * 1e-3
        target = 1.0 + 0.5 * math.sin(2 * math.pi * t / 3)
        volts, human = _elbow_law(theta, omega, target, 0.0, p, 0.5)
        result = simulate_fmu(path, start_time=t, stop_time=t + 1e-3, output_interval=1e-3,
                              start_values={"angle_start": theta, "velocity_start": omega,
                                            "armature_voltage": volts, "human_torque": human},
                              output=["elbow_angle", "elbow_velocity"])
        theta, omega = float(result["elbow_angle"][-1]), float(result["elbow_velocity"][-1])
    return clock.spent()


def run_bench(quick: bool = False) -> list[Row]:
    """Per device kind, side by side: its headless session, the device loop alone, the
    Python per-tick loop it replaced, the general-purpose simulators where the kind has
    them, the bare plant (the floor) and the session's replay."""
    rows: list[Row] = []
    baseline = baseline_factors(quick)
    # Pinocchio loads on the first human-torque estimate (~0.3 s, once per process): a
    # server has it loaded, so the first kind's session must not pay it alone.
    importlib.import_module("fmus.rigid_body")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for kind, spec in DEVICES.items():
            if spec.bench_session is None:
                continue
            protocol, settings = spec.bench_session[0], dict(spec.bench_session[1])
            if quick:
                settings["reps"] = 1
            simulated, wall, cpu, session_id = headless_factor(kind, protocol, settings,
                                                               folder)
            rows.append(factor_row(f"{kind}: headless session ({simulated:.0f} s): virtual-"
                                   "device FMU, protocol, SQLite", simulated, wall, cpu,
                                   "target ≥ 100×, aim 500×"))
            loops = device_loop_factors(kind, session_id, folder)
            floor = loops.pop(FLOOR)
            for label, (per_wall, per_cpu) in loops.items():
                rows.append(Row(f"{kind}: {label}", per_cpu, per_wall,
                                "replaying the session's commands, no protocol or store"))
            rows.append(baseline_row(kind, baseline))
            if kind in REFERENCE_LOOPS:
                rows += REFERENCE_LOOPS[kind](quick)
            rows.append(Row(f"{kind}: {FLOOR}", floor[1], floor[0],
                            "one fmi3DoStep over the session's time"))
            conn = store.open_store(folder / f"{kind}.sqlite")
            clock = Clock()
            report = replay_session(conn, session_id)
            rows.append(factor_row(f"{kind}: replay of that session", simulated,
                                   *clock.spent(),
                                   "identical" if report.identical else "DIFFERS"))
            rows.append(preview_row(conn, kind, session_id))
            conn.close()
    return rows


def baseline_factors(quick: bool) -> dict[str, tuple[float, float]] | str:
    """The Python per-tick loop of the last commit that had it: (wall, CPU) factors per
    kind, or why it cannot be measured here."""
    try:
        return python_loop_factors(quick)
    except BaselineUnavailable as e:
        return str(e)


def baseline_row(kind: str, baseline: dict[str, tuple[float, float]] | str) -> Row:
    what = f"{kind}: Python per-tick loop (baseline, commit {BASELINE_COMMIT[:10]})"
    if isinstance(baseline, str) or kind not in baseline:
        return Row(what, math.nan, math.nan, baseline if isinstance(baseline, str)
                   else "not measured for this kind")
    wall, cpu = baseline[kind]
    return Row(what, cpu, wall, "replaying that commit's headless session")


def elbow_reference_loops(quick: bool) -> list[Row]:
    """The elbow simulated by fmpy's simulate_fmu and by SciPy's solve_ivp, the way a
    researcher would without this project."""
    fmu_s, scipy_s = (0.05, 0.2) if quick else (0.2, 1.0)
    return [factor_row("elbow: simulate_fmu loop (one call per tick)", fmu_s,
                       *simulate_fmu_elbow(fmu_s), f"{fmu_s:g} s simulated"),
            factor_row("elbow: SciPy solve_ivp loop (model equations between ticks)", scipy_s,
                       *scipy_elbow(scipy_s), f"{scipy_s:g} s simulated")]


# device kind → rows of general-purpose simulators running its plant and controller
REFERENCE_LOOPS: dict[str, Callable[[bool], list[Row]]] = {
    elbow_model.KIND: elbow_reference_loops}


# kinds whose bench session the preview fits the patient's model from (untimed); the
# others' fits take minutes of CPU (docs/identification.md), so their preview runs on a
# model of their record with no parameter fitted: the same simulation, the simulated
# patient's defaults as its wearer (a preview's time does not depend on the values)
PREVIEW_FITTED = {elbow_model.KIND}
NOTHING_FITTED = {"wearer": [], "device": [], "residual_std_nm": 0.0, "explained": 0.0,
                  "samples": 0}


def preview_row(conn: object, kind: str, session_id: int) -> Row:
    """The what-if preview of the bench session with another k_g, timed whole as the
    therapist waits for it: the patient's model read from the store, the virtual-device
    FMU loaded, the simulation, its scratch store. Target ≤ 1 s for a 60 s protocol."""
    from sessions.identification.identify import identify
    from sessions.identification.models import save_model
    from sessions.preview import GAIN_ALIAS, gain_settings, preview, session_source

    what = f"{kind}: preview of that session's protocol with another k_g (whole)"
    source = session_source(conn, session_id)
    if kind in PREVIEW_FITTED:
        try:
            identify(conn, source.patient_id, kind)
        except ValueError as exc:  # a session the fit cannot use (a --quick one, say)
            return Row(what, math.nan, math.nan, f"not measured: {exc}")
        model = "fitted model"
    else:
        save_model(conn, source.patient_id, kind, (session_id,), NOTHING_FITTED)
        model = "model with nothing fitted"
    gains = [float(source.settings.get(name, 0.5)) for name in
             gain_settings(s.name for s in protocol_class(source.protocol).PARAMETERS)]
    gain = float(np.mean(gains))
    clock = Clock()
    result = preview(conn, source, {GAIN_ALIAS: 0.8 if gain < 0.8 else 0.5})
    wall, cpu = clock.spent()
    duration = result.predicted.metrics.get("duration", math.nan)
    return factor_row(what, duration, wall, cpu,
                      f"{cpu:.2f} s CPU, {wall:.2f} s wall for {duration:.0f} s on a {model}, "
                      f"{60 * cpu / duration:.2f} s CPU and {60 * wall / duration:.2f} s wall "
                      f"per 60 s; target ≤ 1 s for a "
                      f"60 s protocol")


def format_rows(rows: list[Row]) -> str:
    """The table: real-time factors per CPU second and per wall second, the load."""
    width = max(len(r.what) for r in rows)
    title = "real-time factor (× real time)"
    head = f"{title:<{width}}  {'per CPU s':>10} {'per wall s':>10}  load"
    return "\n".join([head] + [f"{r.what:<{width}}  {_factor(r.per_cpu)} {_factor(r.per_wall)}  "
                                f"{r.load:4.1f}  {r.note}" for r in rows])


def _factor(x: float) -> str:
    return f"{x:9.1f}×" if x >= 10 else f"{x:9.3g}×"
