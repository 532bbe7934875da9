"""FMU variables and the files generated from them.

Every device states its variables once (in Python, next to its parameter
set); from that single list come the FMI 3 `modelDescription.xml`, the FMI 3
`buildDescription.xml` and the C header `model_variables.h` that the shared
glue and the device's `model.c` compile against. Value references are the
positions in the list, with 0 reserved for `time`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import uuid
from dataclasses import dataclass
from typing import Any, Literal
from xml.sax.saxutils import quoteattr

Causality = Literal["parameter", "input", "output", "local"]
Variability = Literal["fixed", "tunable", "discrete", "continuous"]

# SI base-unit exponents (kg, m, s, A, rad) of every unit the devices use.
UNITS: dict[str, dict[str, int]] = {
    "s": {"s": 1},
    "m": {"m": 1},
    "kg": {"kg": 1},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N/m": {"kg": 1, "s": -2},
    "N.s/m": {"kg": 1, "s": -1},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
    "kg.m2": {"kg": 1, "m": 2},
    "J": {"kg": 1, "m": 2, "s": -2},
    "W": {"kg": 1, "m": 2, "s": -3},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "A": {"A": 1},
    "Ohm": {"kg": 1, "m": 2, "s": -3, "A": -2},
    "V.s/rad": {"kg": 1, "m": 2, "s": -2, "A": -1, "rad": -1},
    "N.m/A": {"kg": 1, "m": 2, "s": -2, "A": -1},
    "s/m": {"s": 1, "m": -1},
    "1": {},
}


@dataclass(frozen=True)
class Variable:
    """One Float64 variable of an FMU, in SI units."""

    name: str
    causality: Causality
    variability: Variability
    unit: str
    description: str
    start: float | tuple[float, ...] | None = None
    min: float | None = None
    max: float | None = None
    shape: tuple[int, ...] = ()  # an array's dimensions (FMI 3 <Dimension>); () a scalar

    def __post_init__(self) -> None:
        if self.unit not in UNITS:
            raise ValueError(f"variable {self.name}: unknown unit {self.unit!r}")
        if any(d < 1 for d in self.shape):
            raise ValueError(f"variable {self.name}: dimensions must be >= 1, got {self.shape}")
        needs_start = self.causality in ("parameter", "input")
        if needs_start and self.start is None:
            raise ValueError(f"variable {self.name}: a {self.causality} needs a start value")
        if isinstance(self.start, tuple) and len(self.start) != self.size:
            raise ValueError(f"variable {self.name}: {len(self.start)} start values for "
                             f"{self.size} elements")
        for value in self.starts() if self.start is not None else ():
            if self.min is not None and value < self.min:
                raise ValueError(f"variable {self.name}: start {value} < min {self.min}")
            if self.max is not None and value > self.max:
                raise ValueError(f"variable {self.name}: start {value} > max {self.max}")

    @property
    def size(self) -> int:
        """Number of elements (1 for a scalar)."""
        return math.prod(self.shape)

    def starts(self) -> tuple[float, ...]:
        """The start value of every element (0 where none is declared)."""
        if self.start is None:
            return (0.0,) * self.size
        if isinstance(self.start, tuple):
            return tuple(float(v) for v in self.start)
        return (float(self.start),) * self.size


def param(
    value: float,
    unit: str,
    description: str,
    *,
    min: float | None = None,
    max: float | None = None,
    tunable: bool = False,
) -> Any:
    """A dataclass field that is also an FMU parameter (seed default, SI unit, range)."""
    meta = {"unit": unit, "description": description, "min": min, "max": max, "tunable": tunable}
    return dataclasses.field(default=value, metadata=meta)


def parameter_variables(parameters: Any) -> list[Variable]:
    """The FMU parameters of a parameter-set dataclass, with its values as start values."""
    out = []
    for f in dataclasses.fields(parameters):
        if "unit" not in f.metadata:
            continue
        m = f.metadata
        out.append(
            Variable(
                name=f.name,
                causality="parameter",
                variability="tunable" if m["tunable"] else "fixed",
                unit=m["unit"],
                description=m["description"],
                start=float(getattr(parameters, f.name)),
                min=m["min"],
                max=m["max"],
            )
        )
    return out


def parameter_ranges(parameters: Any) -> dict[str, tuple[float | None, float | None]]:
    """Allowed range of each physical parameter of a parameter-set dataclass."""
    return {
        f.name: (f.metadata["min"], f.metadata["max"])
        for f in dataclasses.fields(parameters)
        if "unit" in f.metadata
    }


def check_parameters(parameters: Any) -> None:
    """Raise ValueError naming the first parameter outside its declared range."""
    for name, (lo, hi) in parameter_ranges(parameters).items():
        value = float(getattr(parameters, name))
        if value != value:
            raise ValueError(f"parameter {name} is NaN")
        if lo is not None and value < lo:
            raise ValueError(f"parameter {name} = {value} is below its minimum {lo}")
        if hi is not None and value > hi:
            raise ValueError(f"parameter {name} = {value} is above its maximum {hi}")


@dataclass(frozen=True)
class FmuDefinition:
    """What the build needs to make one FMU."""

    model_name: str
    description: str
    source_dir: str  # folder under fmus/c holding model.c
    variables: tuple[Variable, ...]
    n_states: int
    step_size: float  # default communication step (s)
    stop_time: float = 10.0
    # A virtual device (plant + firmware + simulated wearer): the firmware
    # controller's name under fmus/c/firmware (e.g. "elbow"); None for a plant.
    firmware: str | None = None

    def __post_init__(self) -> None:
        names = [v.name for v in self.variables]
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            raise ValueError(f"{self.model_name}: variable names used twice: {repeated}")

    def value_references(self) -> dict[str, int]:
        return {v.name: i + 1 for i, v in enumerate(self.variables)}

    def instantiation_token(self) -> str:
        digest = hashlib.sha256(self.c_header(token="").encode()).hexdigest()
        return "{" + str(uuid.UUID(digest[:32])) + "}"

    # --- generated files -------------------------------------------------

    def model_description(self) -> str:
        used_units = sorted({v.unit for v in self.variables if v.unit != "1"} | {"s"})
        lines = [
            '<?xml version="1.0" encoding="UTF-8"?>',
            "<fmiModelDescription",
            '  fmiVersion="3.0"',
            f'  modelName="{self.model_name}"',
            f"  description={quoteattr(self.description)}",
            '  generationTool="exotwin fmus build"',
            f'  instantiationToken="{self.instantiation_token()}">',
            "",
            f'  <CoSimulation modelIdentifier="{self.model_name}"',
            '    canHandleVariableCommunicationStepSize="true"',
            '    canGetAndSetFMUState="true" canSerializeFMUState="true"',
            '    providesIntermediateUpdate="false" canReturnEarlyAfterIntermediateUpdate="false"',
            '    hasEventMode="false"/>',
            "",
            "  <UnitDefinitions>",
        ]
        for unit in used_units:
            exps = " ".join(f'{k}="{e}"' for k, e in UNITS[unit].items())
            lines.append(f'    <Unit name="{unit}"><BaseUnit {exps}/></Unit>')
        lines += [
            "  </UnitDefinitions>",
            "",
            "  <LogCategories>",
            '    <Category name="logStatusError" description="Refused calls and bad values"/>',
            "  </LogCategories>",
            "",
            f'  <DefaultExperiment startTime="0" stopTime="{self.stop_time}" '
            f'stepSize="{self.step_size}"/>',
            "",
            "  <ModelVariables>",
            '    <Float64 name="time" valueReference="0" causality="independent" '
            'variability="continuous" unit="s" description="Simulation time"/>',
        ]
        refs = self.value_references()
        for v in self.variables:
            attrs = [
                f'name="{v.name}"',
                f'valueReference="{refs[v.name]}"',
                f'causality="{v.causality}"',
                f'variability="{v.variability}"',
            ]
            if v.unit != "1":
                attrs.append(f'unit="{v.unit}"')
            if v.min is not None:
                attrs.append(f'min="{v.min!r}"')
            if v.max is not None:
                attrs.append(f'max="{v.max!r}"')
            if v.start is not None:
                attrs.append('start="' + " ".join(repr(x) for x in v.starts()) + '"'
                             if v.shape else f'start="{v.start!r}"')
            attrs.append(f"description={quoteattr(v.description)}")
            if not v.shape:
                lines.append("    <Float64 " + " ".join(attrs) + "/>")
                continue
            lines.append("    <Float64 " + " ".join(attrs) + ">")
            lines += [f'      <Dimension start="{d}"/>' for d in v.shape]
            lines.append("    </Float64>")
        lines += ["  </ModelVariables>", "", "  <ModelStructure>"]
        for v in self.variables:
            if v.causality == "output":
                lines.append(f'    <Output valueReference="{refs[v.name]}"/>')
        for v in self.variables:
            if v.causality == "output":
                lines.append(f'    <InitialUnknown valueReference="{refs[v.name]}"/>')
        lines += ["  </ModelStructure>", "", "</fmiModelDescription>", ""]
        return "\n".join(lines)

    def source_files(self) -> tuple[str, ...]:
        """The C files compiled into the FMU, relative to its sources/ folder."""
        plant = ("fmi_glue.c", "model.c")
        if self.firmware is None:
            return plant
        return plant + ("virtual_device.c", "device_io.c", "firmware/device.c",
                        "firmware/supervisor.c", "firmware/wearer.c", "firmware/deadbeat.c",
                        f"firmware/{self.firmware}.c")

    def build_description(self) -> str:
        return "\n".join(
            [
                '<?xml version="1.0" encoding="UTF-8"?>',
                '<fmiBuildDescription fmiVersion="3.0">',
                f'  <BuildConfiguration modelIdentifier="{self.model_name}">',
                '    <SourceFileSet language="C99">',
                *(f'      <SourceFile name="{name}"/>' for name in self.source_files()),
                *([f'      <PreprocessorDefinition name="FW_DEVICE_{self.firmware.upper()}" '
                   'value="1"/>'] if self.firmware else []),
                "    </SourceFileSet>",
                "  </BuildConfiguration>",
                "</fmiBuildDescription>",
                "",
            ]
        )

    def c_header(self, token: str | None = None) -> str:
        if token is None:
            token = self.instantiation_token()
        causality = {"parameter": "PARAMETER", "input": "INPUT", "output": "OUTPUT",
                     "local": "LOCAL"}
        variability = {"fixed": "FIXED", "tunable": "TUNABLE", "discrete": "DISCRETE",
                       "continuous": "CONTINUOUS"}
        refs = self.value_references()
        offsets, slots = {}, 1  # slot 0 is time
        for v in self.variables:
            offsets[v.name] = slots
            slots += v.size
        lines = [
            "/* Generated by `exotwin fmus build` from the device's variable list. Do not edit. */",
            "#ifndef MODEL_VARIABLES_H",
            "#define MODEL_VARIABLES_H",
            "",
            f'#define MODEL_NAME "{self.model_name}"',
            f'#define INSTANTIATION_TOKEN "{token}"',
            f"#define NV {len(self.variables) + 1}",
            f"#define NSLOTS {slots}",
            f"#define NX {self.n_states}",
        ]
        if self.firmware is not None:
            lines.append("#define VIRTUAL_DEVICE 1")
        lines += ["", "enum {", "    VR_time = 0,"]
        lines += [f"    VR_{v.name} = {refs[v.name]}," for v in self.variables]
        lines += ["};", "", "enum {", "    AT_time = 0,"]
        lines += [f"    AT_{v.name} = {offsets[v.name]}," for v in self.variables]
        lines += [
            "};",
            "",
            "static const VariableInfo VARIABLES[NV] = {",
            '    {"time", CAUSALITY_INDEPENDENT, VARIABILITY_CONTINUOUS, -HUGE_VAL, HUGE_VAL, '
            '0, 1},',
        ]
        for v in self.variables:
            lo = repr(v.min) if v.min is not None else "-HUGE_VAL"
            hi = repr(v.max) if v.max is not None else "HUGE_VAL"
            lines.append(
                f'    {{"{v.name}", CAUSALITY_{causality[v.causality]}, '
                f"VARIABILITY_{variability[v.variability]}, {lo}, {hi}, {offsets[v.name]}, "
                f"{v.size}}},"
            )
        starts = ["0.0"] + [repr(x) for v in self.variables for x in v.starts()]
        lines += ["};", "", "static const double START_VALUES[NSLOTS] = {"]
        lines += [f"    {', '.join(starts[i:i + 6])}," for i in range(0, len(starts), 6)]
        lines += ["};", "", "#endif", ""]
        return "\n".join(lines)
