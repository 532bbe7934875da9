"""Shared fixtures: the FMUs are built once (make test builds them first); child processes
and Zenoh sessions a test opens are closed after it whatever happens."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import zenoh

from fmus.build import build_all, fmu_dir
from fmus.devices import DEVICES
from server.transport import ZenohTransport
from tests.browser_support import BrowserWatch
from tests.support import Child

# `make test` runs the suite on two pytest-xdist workers (--dist loadgroup), a test
# file's tests on one worker so that its module fixtures are set up once. The browser
# test files all go to the same worker, one after the other: each drives a console
# server, its devices and a Chromium, and two at once would only queue for the same
# two cores.
BROWSER_GROUP = "browser"


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        browser = hasattr(item.module, "CHROMIUM") or "browser_watch" in item.fixturenames
        item.add_marker(pytest.mark.xdist_group(BROWSER_GROUP if browser else item.path.name))


@pytest.fixture(scope="session")
def built_fmus() -> dict[str, Path]:
    """Paths of the three FMUs by device kind, building them if missing."""
    paths = {kind: fmu_dir() / f"{d.model_name}.fmu" for kind, d in DEVICES.items()}
    if not all(p.exists() for p in paths.values()):
        build_all()
    return paths


@pytest.fixture
def spawn() -> Iterator[Callable[..., Child]]:
    """`spawn(*args)` runs `python *args` from the checkout as a `Child`; every child is
    stopped (stdin closed, then killed if need be) after the test, last first."""
    children: list[Child] = []

    def start(*args: str) -> Child:
        child = Child([sys.executable, *args])
        children.append(child)
        return child

    yield start
    for child in reversed(children):
        child.stop()


@pytest.fixture
def transports() -> Iterator[Callable[[zenoh.Config], ZenohTransport]]:
    """`transports(config)` opens a ZenohTransport that is closed after the test."""
    opened: list[ZenohTransport] = []

    def open_(config: zenoh.Config) -> ZenohTransport:
        transport = ZenohTransport.open(config)
        opened.append(transport)
        return transport

    yield open_
    for transport in reversed(opened):
        transport.close()


@pytest.fixture(scope="session")
def browser_watch() -> Iterator[BrowserWatch]:
    """Collects, over the whole test session, the console messages of every browser page
    and the log of every console server of the browser tests; at the end: not one
    "Tried to update non-existent component" error and not one server traceback."""
    watch = BrowserWatch()
    yield watch
    problems = watch.problems()
    assert not problems, f"{len(problems)} browser errors or server tracebacks: " \
        + "\n".join(problems[:5])
