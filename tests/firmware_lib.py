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
