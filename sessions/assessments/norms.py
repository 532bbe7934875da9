"""Normative comparison: an assessment's results against reference values from published
studies (norms.json, which cites each source), as % of the norm's mean and as a z-score
in its standard deviations where the source gives them.

A norm is for a test angle (`angle_deg`, isometric) or a test speed (`speed_dps`,
isokinetic), and may require settings of the session (`settings`: an isokinetic norm
measured concentrically compares no eccentric test)."""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

NORMS_FILE = Path(__file__).with_name("norms.json")
# a result at a test angle or speed this close to the norm's compares
TOLERANCE = {"angle_deg": 5.0, "speed_dps": 5.0}
# e.g. peak_torque_per_kg_extension_80_knee: result, direction, test angle or speed, joint
_RESULT = re.compile(r"^(?P<result>[a-z_]+?)_(?P<direction>flexion|extension)_"
                     r"(?P<at>[0-9.]+)_(?P<joint>[a-z]+)$")


@dataclass(frozen=True)
class NormComparison:
    name: str  # the result compared, e.g. peak_torque_per_kg_extension_80_knee
    value: float
    mean: float
    sd: float | None  # None: the source gives no standard deviation
    unit: str
    citation: str
    population: str
    sex: str  # who the norm is for: sex and age band (years)
    age_min: int
    age_max: int

    @property
    def band(self) -> str:
        """Who the norm is for, in English: 'female, 18–41 years'."""
        return f"{self.sex}, {self.age_min}–{self.age_max} years"

    @property
    def percent_of_norm(self) -> float:
        return 100.0 * self.value / self.mean

    @property
    def z_score(self) -> float | None:
        return None if self.sd is None else (self.value - self.mean) / self.sd


@cache
def _table() -> dict[str, Any]:
    return json.loads(NORMS_FILE.read_text())


def _covers(norm: Mapping[str, Any], protocol: str, sex: str, match: re.Match[str],
            settings: Mapping[str, Any]) -> bool:
    at = next(k for k in TOLERANCE if k in norm)  # the norm's test angle or speed
    return (norm["protocol"] == protocol and norm["sex"] == sex
            and norm["result"] == match["result"] and norm["joint"] == match["joint"]
            and norm["direction"] == match["direction"]
            and abs(float(match["at"]) - norm[at]) <= TOLERANCE[at]
            and all(settings.get(k) == v for k, v in norm.get("settings", {}).items()))


def compare_to_norms(protocol: str, results: Mapping[str, float], sex: str,
                     settings: Mapping[str, Any] | None = None) -> list[NormComparison]:
    """Each result of `protocol` (run with `settings`) that a norm for `sex` covers,
    against that norm. The store holds no birth dates, so the norm's age band is
    stated, not matched."""
    table = _table()
    out = []
    for name, value in sorted(results.items()):
        match = _RESULT.match(name)
        if match is None:
            continue
        for norm in table["norms"]:
            if _covers(norm, protocol, sex, match, settings or {}):
                source = table["sources"][norm["source"]]
                where = f" doi:{source['doi']}" if source.get("doi") else f" {source['url']}"
                out.append(NormComparison(
                    name, value, norm["mean"], norm.get("sd"), norm["unit"],
                    source["citation"] + where, source["population"], sex,
                    int(norm["age_min"]), int(norm["age_max"])))
    return out
