"""A plant FMU stepped at a fixed communication step, as fast as fmpy allows.

The hot path calls fmpy's raw ctypes functions (fmi3SetFloat64, fmi3DoStep,
fmi3GetFloat64) with value-reference and value arrays allocated once, and
checks each status itself; the wrapper methods cost twice as much per call.
Time is `step_index * step`, never an accumulated sum, so a session is a
pure function of its step count. The continuous states are read and written
through the glue's own exported functions (declared in fmus/c/fmi_glue.h),
never through the layout of a serialized FMU state.
"""

from __future__ import annotations

import ctypes
import dataclasses
import functools
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi3 import FMU3Slave, fmi3Float64, fmi3ValueReference

from fmus.build import fmu_path
from fmus.devices import device

_OK = 0
_STATES = ctypes.POINTER(fmi3Float64)


class PlantError(RuntimeError):
    """The FMU refused a call; the message carries the FMU's own log."""


def _bind(dll: Any, name: str, *argtypes: Any) -> Any:
    fn = getattr(dll, name)
    fn.argtypes = [ctypes.c_void_p, *argtypes]
    fn.restype = ctypes.c_int
    return fn


def _runtime_file(name: str) -> bool:
    return name.startswith("binaries/") or name == "modelDescription.xml"


@functools.cache
def _unpacked(path: str, mtime: float) -> tuple[str, Any]:
    # one extraction per FMU file and process: instances share the unzipped binary.
    # Only what an instance loads (not the sources), and the model description not
    # checked against the FMI schema again: tests/test_fmus.py and test_firmware.py
    # validate every built FMU, and the check costs 3-10 ms of every session's start.
    return (extract(path, include=_runtime_file),
            read_model_description(path, validate=False))


def unpacked(path: Path) -> tuple[str, Any]:
    """(unzipped folder, model description) of a built FMU, once per file and process;
    a rebuilt FMU (a new mtime) is unpacked again."""
    return _unpacked(str(path), path.stat().st_mtime)


class Plant:
    """One FMU instance: set inputs, step, read outputs, by name or by array."""

    def __init__(self, kind: str, parameters: Any, inputs: Sequence[str],
                 outputs: Sequence[str], step: float = 1e-3, name: str = "plant") -> None:
        model = device(kind)
        path = fmu_path(model.model_name)
        unzipdir, md = unpacked(path)
        self.kind = kind
        self.step_size = step
        self.variables = {v.name: v for v in md.modelVariables}
        self.log: list[str] = []
        self._fmu = FMU3Slave(guid=md.guid, unzipDirectory=unzipdir,
                              modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self._fmu.instantiate(loggingOn=True, logMessage=self._log_message)
        self._set_fn = self._fmu._functions["fmi3SetFloat64"]
        self._get_fn = self._fmu._functions["fmi3GetFloat64"]
        self._step_fn = self._fmu._functions["fmi3DoStep"]
        self._instance = self._fmu.component
        dll = self._fmu.dll
        count = _bind(dll, "exotwinGetNumberOfContinuousStates", ctypes.POINTER(ctypes.c_size_t))
        self._get_states_fn = _bind(dll, "exotwinGetContinuousStates", _STATES, ctypes.c_size_t)
        self._set_states_fn = _bind(dll, "exotwinSetContinuousStates", _STATES, ctypes.c_size_t)
        n_states = ctypes.c_size_t()
        self._check(count(self._instance, ctypes.byref(n_states)), "counting continuous states")
        self.n_states = n_states.value
        self.input_names = tuple(inputs)
        self.output_names = tuple(outputs)
        self._in_vr = self._vrs(self.input_names)
        self._out_vr = self._vrs(self.output_names)
        self._in = (fmi3Float64 * len(self.input_names))()
        self._out = (fmi3Float64 * len(self.output_names))()
        self.inputs = np.frombuffer(self._in, dtype=np.float64)
        self.outputs = np.frombuffer(self._out, dtype=np.float64)
        self._flags = [ctypes.c_bool() for _ in range(3)]
        self._last = fmi3Float64()
        self.step_index = 0
        self.parameters = parameters
        try:
            self._initialize(parameters)
        except PlantError:
            self.close()
            raise

    # -------------------------------------------------------------- set-up

    def _log_message(self, _env: Any, _status: int, _category: bytes, message: bytes) -> None:
        self.log.append(message.decode(errors="replace"))

    def _vrs(self, names: Sequence[str]) -> Any:
        missing = [n for n in names if n not in self.variables]
        if missing:
            raise ValueError(f"{self.kind} FMU has no variables {missing}")
        return (fmi3ValueReference * len(names))(*[self.variables[n].valueReference
                                                  for n in names])

    def _check(self, status: int, what: str) -> None:
        if status != _OK:
            detail = self.log[-1] if self.log else "no message"
            raise PlantError(f"{self.kind} FMU: {what} failed: {detail}")

    def _initialize(self, parameters: Any) -> None:
        self._stepping = False
        functions = self._fmu._functions
        self._check(functions["fmi3EnterInitializationMode"](self._instance, False, 0.0, 0.0,
                                                              False, 0.0),
                    "entering initialization")
        values = {k: float(v) for k, v in dataclasses.asdict(parameters).items()
                  if k in self.variables}
        self.set(**values)
        self._check(functions["fmi3ExitInitializationMode"](self._instance), "initialization")
        self._stepping = True
        self.step_index = 0
        self.read()

    def reset(self, parameters: Any | None = None) -> None:
        """Back to t = 0 with these (or the same) parameters."""
        self._fmu.reset()
        self.parameters = parameters or self.parameters
        self._initialize(self.parameters)

    # -------------------------------------------------------------- by name

    def set(self, **values: float) -> None:
        names = list(values)
        vr = self._vrs(names)
        arr = (fmi3Float64 * len(names))(*[float(values[n]) for n in names])
        self._check(self._set_fn(self._instance, vr, len(names), arr, len(names)),
                    f"setting {', '.join(names)}")

    def get(self, *names: str) -> list[float]:
        vr = self._vrs(names)
        arr = (fmi3Float64 * len(names))()
        self._check(self._get_fn(self._instance, vr, len(names), arr, len(names)), "get")
        return list(arr)

    # -------------------------------------------------------------- hot path

    def write(self) -> None:
        """Send `self.inputs` (already filled in place) to the FMU."""
        n = len(self.input_names)
        self._check(self._set_fn(self._instance, self._in_vr, n, self._in, n), "setting inputs")

    def advance(self) -> None:
        """One communication step."""
        f = self._flags
        t = self.step_index * self.step_size
        status = self._step_fn(self._instance, fmi3Float64(t), fmi3Float64(self.step_size),
                               ctypes.c_bool(True), ctypes.byref(f[0]), ctypes.byref(f[1]),
                               ctypes.byref(f[2]), ctypes.byref(self._last))
        self._check(status, f"doStep at t = {t:.6f} s")
        self.step_index += 1

    def read(self) -> np.ndarray:
        """Refresh and return `self.outputs` (a view; copy it to keep it)."""
        n = len(self.output_names)
        self._check(self._get_fn(self._instance, self._out_vr, n, self._out, n), "get outputs")
        return self.outputs

    def step(self, inputs: np.ndarray | Sequence[float] | None = None) -> np.ndarray:
        """Set inputs, step once, read outputs."""
        if inputs is not None:
            self.inputs[:] = inputs
        self.write()
        self.advance()
        return self.read()

    # -------------------------------------------------------------- state

    def continuous_states(self) -> np.ndarray:
        """A copy of the FMU's `n_states` continuous states, in its model's order (SI)."""
        x = (fmi3Float64 * self.n_states)()
        self._check(self._get_states_fn(self._instance, x, self.n_states),
                    "reading the continuous states")
        return np.array(x, dtype=np.float64)

    def set_continuous_states(self, x: np.ndarray | Sequence[float]) -> None:
        """Replace the continuous states (model order, SI); time, inputs and parameters
        stay, the outputs follow. The FMU refuses a wrong length or a non-finite value
        (PlantError) and then keeps its state."""
        values = np.ascontiguousarray(x, dtype=np.float64)
        if values.ndim != 1:
            raise ValueError(f"continuous states must be one-dimensional, not {values.shape}")
        self._check(self._set_states_fn(self._instance, values.ctypes.data_as(_STATES),
                                        values.size),
                    f"setting {values.size} continuous states")

    @property
    def time(self) -> float:
        return self.step_index * self.step_size

    def close(self) -> None:
        """Free the instance; the FMU allows terminate only once it is stepping, which a
        plant whose (re)initialization was refused never got to."""
        if self._stepping:
            self._fmu.terminate()
        self._fmu.freeInstance()
