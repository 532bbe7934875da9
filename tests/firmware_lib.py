"""The firmware's portable C (fmus/c/firmware/) compiled on its own into a shared
library, for tests that call its functions directly (no FMU around them), with
ctypes mirrors of its plain structs."""

from __future__ import annotations

import ctypes
import subprocess
from pathlib import Path

FIRMWARE = Path(__file__).resolve().parent.parent / "fmus" / "c" / "firmware"
MAX_JOINTS = 3


class Supervisor(ctypes.Structure):
    _fields_ = [("n", ctypes.c_int),
                ("mechanical", (ctypes.c_double * 2) * MAX_JOINTS),
                ("rom", (ctypes.c_double * 2) * MAX_JOINTS),
                ("cap", ctypes.c_double * MAX_JOINTS),
                ("speed_cap", ctypes.c_double * MAX_JOINTS),
                ("margin", ctypes.c_double), ("watchdog", ctypes.c_double),
                ("silent_for", ctypes.c_double), ("flags", ctypes.c_uint),
                ("estop", ctypes.c_int), ("fault", ctypes.c_int),
                ("fault_joint", ctypes.c_int), ("fault_value", ctypes.c_double)]


class Event(ctypes.Structure):
    _fields_ = [("code", ctypes.c_int), ("joint", ctypes.c_int), ("value", ctypes.c_double)]


class Deadbeat(ctypes.Structure):
    _fields_ = [("n", ctypes.c_int), ("phi", (ctypes.c_double * 3) * 3),
                ("gamma", ctypes.c_double * 3), ("c", ctypes.c_double * 3),
                ("l", ctypes.c_double * 2), ("k", ctypes.c_double * 3),
                ("limit", ctypes.c_double)]


DEVICES = ("ELBOW", "KNEE_ANKLE", "SIT_TO_STAND")  # FW_DEVICE_<kind>: device.h's choice
PORTABLE = ("-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror")


def compile_portably(folder: Path) -> list[Path]:
    """Every firmware source compiled on its own as strict C99 with warnings as errors,
    once per device (device.h includes the device's controller): the shared ones for
    each, a device's controller for its own; the objects."""
    controllers = {f"{d.lower()}.c" for d in DEVICES}
    objects = []
    for device in DEVICES:
        for source in sorted(FIRMWARE.glob("*.c")):
            if source.name in controllers and source.name != f"{device.lower()}.c":
                continue
            out = folder / f"{device.lower()}_{source.stem}.o"
            subprocess.run(["cc", *PORTABLE, "-O2", f"-DFW_DEVICE_{device}", "-I", str(FIRMWARE),
                            "-c", str(source), "-o", str(out)], check=True)
            objects.append(out)
    return objects


def build(folder: Path) -> ctypes.CDLL:
    """Compile supervisor.c and deadbeat.c with warnings as errors; load the library."""
    out = folder / "libfirmware.so"
    sources = [str(FIRMWARE / name) for name in ("supervisor.c", "deadbeat.c")]
    subprocess.run(["cc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-shared", "-fPIC",
                    "-o", str(out), *sources, "-lm"], check=True)
    lib = ctypes.CDLL(str(out))
    lib.fw_deadbeat_step.restype = ctypes.c_double
    lib.fw_deadbeat_step.argtypes = [ctypes.POINTER(Deadbeat), ctypes.POINTER(ctypes.c_double),
                                     ctypes.c_double, ctypes.c_double, ctypes.c_double]
    lib.fw_check.argtypes = [ctypes.POINTER(Supervisor), ctypes.POINTER(ctypes.c_double),
                             ctypes.POINTER(ctypes.c_double), ctypes.c_double,
                             ctypes.POINTER(Event)]
    lib.fw_supervisor_init.argtypes = [
        ctypes.POINTER(Supervisor), ctypes.c_int, ctypes.POINTER(ctypes.c_double * 2),
        ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_double), ctypes.c_double,
        ctypes.c_double]
    return lib


# ---- the sit-to-stand's controller (fmus/c/firmware/sit_to_stand.c), its law alone

J3 = ctypes.c_double * 3


class ChainBody(ctypes.Structure):
    _fields_ = [("link", ctypes.c_int), ("along", ctypes.c_double), ("mass", ctypes.c_double),
                ("inertia", ctypes.c_double)]


class PlanarChain(ctypes.Structure):
    _fields_ = [("n_links", ctypes.c_int), ("length", J3), ("sign", J3),
                ("n_bodies", ctypes.c_int), ("body", ChainBody * 4),
                ("gravity", ctypes.c_double)]


class SitToStandParameters(ctypes.Structure):
    _fields_ = [("body", PlanarChain), ("tracking", ctypes.c_int), ("coupled", ctypes.c_int),
                ("gpi_k", (ctypes.c_double * 6) * 3), ("pid_kp", J3), ("pid_ki", J3),
                ("pid_kd", J3), ("pid_inertia", J3), ("hold_kp", J3), ("hold_ki", J3),
                ("hold_kd", J3), ("inertia", J3), ("limit", J3)]


class SitToStandState(ctypes.Structure):
    _fields_ = [("chain", (ctypes.c_double * 4) * 3), ("u_integral", J3),
                ("pid_integral", J3), ("hold_integral", J3)]


class Measured(ctypes.Structure):
    _fields_ = [("angle", J3), ("velocity", J3), ("device_torque", J3),
                ("sensors", ctypes.c_double * 8)]


class ControlInput(ctypes.Structure):
    _fields_ = [("mode", ctypes.c_int), ("target", ctypes.POINTER(ctypes.c_double)),
                ("target_velocity", ctypes.POINTER(ctypes.c_double)),
                ("target_acceleration", ctypes.POINTER(ctypes.c_double)),
                ("assist_gain", ctypes.POINTER(ctypes.c_double)),
                ("load_torque", ctypes.POINTER(ctypes.c_double)),
                ("range", ctypes.POINTER(ctypes.c_double * 2)), ("dt", ctypes.c_double),
                ("ahead", ctypes.c_double)]


def build_sit_to_stand(folder: Path) -> ctypes.CDLL:
    """Compile the sit-to-stand's controller on its own (warnings as errors); load it."""
    out = folder / "libsit_to_stand.so"
    subprocess.run(["cc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-shared", "-fPIC",
                    "-DFW_DEVICE_SIT_TO_STAND", "-I", str(FIRMWARE), "-o", str(out),
                    str(FIRMWARE / "sit_to_stand.c"), "-lm"], check=True)
    lib = ctypes.CDLL(str(out))
    lib.fw_control.argtypes = [ctypes.POINTER(SitToStandParameters),
                               ctypes.POINTER(SitToStandState), ctypes.POINTER(Measured),
                               ctypes.POINTER(ControlInput), ctypes.POINTER(ctypes.c_double)]
    lib.fw_controller_reset.argtypes = [ctypes.POINTER(SitToStandState)]
    return lib
