"""Headless performance, measured side by side (`exotwin bench`).

Prints numbers; asserts nothing. For each device, on the same FMU and the
same protocol:
  - our headless session: real-time factor with controller, supervisor,
    simulated patient and SQLite recording in the loop (the virtual-device
    FMU where the kind has one: firmware and wearer in C, one fmi3DoStep per
    10-tick batch);
  - the device loop alone, replaying that session's command timeline: the
    virtual-device FMU, and the bare plant FMU integrating the same simulated
    time in one fmi3DoStep (the floor: C integration, no control);
  - the Python per-tick loop the virtual-device FMUs replaced, measured from
    the last commit that had it (sessions/bench_baseline.py);
  - the same plant and controller the way a researcher would write them
    without this project: SciPy `solve_ivp` on the model equations between
    control ticks, and a loop calling `fmpy.simulate_fmu` once per tick;
  - the replay time of the recorded session.
The baselines are slow, so they run for a shorter simulated time and are
reported per simulated second.
"""

from __future__ import annotations

import math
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
from sessions.replay import rebuild_device, replay_commands, replay_session
from sessions.telemetry import read_telemetry


@dataclass
class Row:
    what: str
    value: float
    unit: str
    note: str = ""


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
    devices = {"device loop": rebuild_device(model)}
    seconds = n / 1000.0

    def factors(start: float, cpu: float) -> tuple[float, float]:
        return (seconds / (time.perf_counter() - start), seconds / (time.process_time() - cpu))

    for label, dev in devices.items():
        start, cpu = time.perf_counter(), time.process_time()
        replay_commands(dev, commands, n, lambda _tick, _row: True)
        out[label] = factors(start, cpu)
        dev.close()
    plant = Plant(kind, devices["device loop"].parameters, (), (), step=seconds)
    start, cpu = time.perf_counter(), time.process_time()
    plant.advance()
    out["bare plant FMU, C integration (floor)"] = factors(start, cpu)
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


def scipy_elbow(seconds: float) -> float:
    """Wall seconds per simulated second: solve_ivp between 1 kHz ticks."""
    p = elbow_model.default_parameters()
    inertia = p.load_inertia + p.reflected_rotor_inertia
    n = p.gear_ratio

    def rhs(_t: float, x: np.ndarray, volts: float, human: float) -> list[float]:
        current = (volts - p.back_emf_constant * n * x[1]) / p.armature_resistance
        torque = n * p.torque_constant * current - p.static_moment * math.cos(x[0]) + human
        return [x[1], torque / inertia]

    x = np.array([p.angle_start, 0.0])
    start = time.perf_counter()
    for k in range(int(seconds * 1000)):
        t = k * 1e-3
        target = 1.0 + 0.5 * math.sin(2 * math.pi * t / 3)
        volts, human = _elbow_law(x[0], x[1], target, 0.0, p, 0.5)
        sol = solve_ivp(rhs, (t, t + 1e-3), x, args=(volts, human), rtol=1e-8, atol=1e-10)
        x = sol.y[:, -1]
    return (time.perf_counter() - start) / seconds


def simulate_fmu_elbow(seconds: float) -> float:
    """Wall seconds per simulated second: one simulate_fmu call per tick,
    the state carried over through the start values."""
    from fmpy import simulate_fmu

    p = elbow_model.default_parameters()
    path = str(fmu_path(elbow_model.MODEL_NAME))
    theta, omega = p.angle_start, 0.0
    start = time.perf_counter()
    for k in range(int(seconds * 1000)):
        t = k * 1e-3
        target = 1.0 + 0.5 * math.sin(2 * math.pi * t / 3)
        volts, human = _elbow_law(theta, omega, target, 0.0, p, 0.5)
        result = simulate_fmu(path, start_time=t, stop_time=t + 1e-3, output_interval=1e-3,
                              start_values={"angle_start": theta, "velocity_start": omega,
                                            "armature_voltage": volts, "human_torque": human},
                              output=["elbow_angle", "elbow_velocity"])
        theta, omega = float(result["elbow_angle"][-1]), float(result["elbow_velocity"][-1])
    return (time.perf_counter() - start) / seconds


def run_bench(quick: bool = False) -> list[Row]:
    rows: list[Row] = []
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
            factor = simulated / wall
            rows.append(Row(f"{kind}: headless real-time factor ({simulated:.0f} s session)",
                            factor, "×", f"target ≥ 100×; {simulated / cpu:.0f}× per CPU second"))
            conn = store.open_store(folder / f"{kind}.sqlite")
            start = time.perf_counter()
            report = replay_session(conn, session_id)
            replay_wall = time.perf_counter() - start
            conn.close()
            rows.append(Row(f"{kind}: replay of that session", replay_wall, "s",
                            "identical" if report.identical else "DIFFERS"))
            for label, (loop, per_cpu) in device_loop_factors(kind, session_id, folder).items():
                rows.append(Row(f"{kind}: {label}, real-time factor", loop, "×",
                                f"replaying the session's commands; {per_cpu:.0f}× per CPU s"))
            if kind in REFERENCE_LOOPS:
                rows += REFERENCE_LOOPS[kind](wall / simulated, quick)
    return rows + baseline_rows(quick)


def baseline_rows(quick: bool) -> list[Row]:
    """The Python per-tick loop of the last commit that had it, per kind; one row saying
    why when it cannot be measured here."""
    what = f"Python per-tick loop (baseline, commit {BASELINE_COMMIT[:10]})"
    try:
        measured = python_loop_factors(quick)
    except BaselineUnavailable as e:
        return [Row(what, math.nan, "×", str(e))]
    return [Row(f"{kind}: {what}, real-time factor", wall, "×",
                f"replaying that commit's headless session; {cpu:.0f}× per CPU s")
            for kind, (wall, cpu) in measured.items()]


def elbow_reference_loops(ours: float, quick: bool) -> list[Row]:
    """The elbow simulated by SciPy's solve_ivp and by fmpy's simulate_fmu, against our
    headless loop's `ours` (wall s per simulated s)."""
    scipy_cost = scipy_elbow(0.2 if quick else 1.0)
    fmu_cost = simulate_fmu_elbow(0.05 if quick else 0.2)
    return [Row("elbow: SciPy solve_ivp loop, wall per simulated s", scipy_cost, "s",
                f"ours is {scipy_cost / ours:.1f}× faster"),
            Row("elbow: simulate_fmu loop, wall per simulated s", fmu_cost, "s",
                f"ours is {fmu_cost / ours:.1f}× faster")]


# device kind → rows comparing its headless loop with general-purpose simulators
REFERENCE_LOOPS: dict[str, Callable[[float, bool], list[Row]]] = {
    elbow_model.KIND: elbow_reference_loops}


def format_rows(rows: list[Row]) -> str:
    width = max(len(r.what) for r in rows)
    return "\n".join(f"{r.what:<{width}}  {r.value:12.3f} {r.unit:3s}  {r.note}" for r in rows)
