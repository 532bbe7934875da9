"""Normative comparison: an assessment's results against reference values from published
studies (norms.json, which cites each source), as % of the norm's mean and as a z-score
in its standard deviations."""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

NORMS_FILE = Path(__file__).with_name("norms.json")
ANGLE_TOLERANCE_DEG = 5.0  # a result at a test angle this close to the norm's compares
# e.g. peak_torque_per_kg_extension_80_knee: result, direction, angle, joint
_RESULT = re.compile(r"^(?P<result>[a-z_]+?)_(?P<direction>flexion|extension)_"
                     r"(?P<angle>[0-9.]+)_(?P<joint>[a-z]+)$")


@dataclass(frozen=True)
class NormComparison:
    name: str  # the result compared, e.g. peak_torque_per_kg_extension_80_knee
    value: float
    mean: float
    sd: float
    unit: str
    citation: str
    population: str
    band: str  # who the norm is for: sex and age band

    @property
    def percent_of_norm(self) -> float:
        return 100.0 * self.value / self.mean

    @property
    def z_score(self) -> float:
        return (self.value - self.mean) / self.sd


@cache
def _table() -> dict[str, Any]:
    return json.loads(NORMS_FILE.read_text())


def compare_to_norms(protocol: str, results: dict[str, float], sex: str
                     ) -> list[NormComparison]:
    """Each result of `protocol` that a norm for `sex` covers, against that norm. The
    store holds no birth dates, so the norm's age band is stated, not matched."""
    table = _table()
    out = []
    for name, value in sorted(results.items()):
        match = _RESULT.match(name)
        if match is None:
            continue
        for norm in table["norms"]:
            if (norm["protocol"] == protocol and norm["sex"] == sex
                    and norm["result"] == match["result"] and norm["joint"] == match["joint"]
                    and norm["direction"] == match["direction"]
                    and abs(float(match["angle"]) - norm["angle_deg"]) <= ANGLE_TOLERANCE_DEG):
                source = table["sources"][norm["source"]]
                out.append(NormComparison(
                    name, value, norm["mean"], norm["sd"], norm["unit"],
                    f"{source['citation']} doi:{source['doi']}", source["population"],
                    f"{sex}, {norm['age_min']}–{norm['age_max']} years"))
    return out
