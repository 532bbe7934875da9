"""docs/device-protocol.md is the whole contract for outside device makers: the numbers and
names it restates from the code are generated from the code, and it cites nothing they
cannot see."""

from __future__ import annotations

import re

import pytest

from fmus.devices import DEVICES
from fmus.variables import parameter_variables
from server import device_doc


def _text() -> str:
    return device_doc.DOC.read_text(encoding="utf-8")


def test_generated_blocks_match_the_code():
    text = _text()
    assert device_doc.render(text) == text, "run python -m server.device_doc"
    for spec in DEVICES.values():
        for v in parameter_variables(spec.default_parameters()):
            assert f"| `{v.name}` | {v.unit} |" in text
    assert "| device watchdog | 500 ms |" in text and "| lost device | 500 ms |" in text


def test_a_stale_block_is_rewritten_and_a_missing_marker_is_an_error():
    text = _text()
    stale = text.replace("| `shank_mass` |", "| `m1` |", 1)
    assert stale != text and device_doc.render(stale) == text
    with pytest.raises(ValueError, match="generated:kinds"):
        device_doc.render(text.replace("<!-- end generated:kinds -->", ""))


def test_the_document_cites_nothing_a_device_maker_cannot_see():
    visible = re.sub(r"<!--.*?-->", "", _text(), flags=re.DOTALL)
    # zenoh-pico's calls (z_...) are public API; our own function names are not
    for pattern in (r"\b\w+\.py\b", r"\bseed\b", r"\b(?:server|sessions|fmus)\.\w+",
                    r"\b(?!z_)[a-z]+_[a-z_]+\(", r"\beq\. ?\d", r"\bTable \d"):
        found = re.findall(pattern, visible)
        assert not found, f"{pattern}: {found}"
