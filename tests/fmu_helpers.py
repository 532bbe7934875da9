"""A thin test-side wrapper over fmpy's FMU3Slave: names instead of value
references. Independent of the project's own stepping code on purpose, so
the FMU tests check the FMUs and not our importer."""

from __future__ import annotations

from pathlib import Path

from fmpy import extract, instantiate_fmu, read_model_description


class NamedFmu:
    def __init__(self, path: Path) -> None:
        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.messages: list[str] = []

        def logger(_env: object, status: int, _category: bytes, message: bytes) -> None:
            self.messages.append(message.decode())

        self.fmu = instantiate_fmu(extract(str(path)), self.md, logger=logger)
        self.time = 0.0

    def start(self, **values: float) -> None:
        """Reset, set parameters/inputs, initialize."""
        self.fmu.reset()
        self.fmu.enterInitializationMode()
        if values:
            self.set(**values)
        self.fmu.exitInitializationMode()
        self.time = 0.0
        self.steps = 0

    def set(self, **values: float) -> None:
        self.fmu.setFloat64([self.vr[k] for k in values], [float(v) for v in values.values()])

    def get(self, *names: str) -> list[float]:
        return list(self.fmu.getFloat64([self.vr[n] for n in names]))

    def step(self, h: float) -> None:
        self.fmu.doStep(currentCommunicationPoint=self.steps * h, communicationStepSize=h)
        self.steps += 1
        self.time = self.steps * h
