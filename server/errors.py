"""What the user asked for cannot be done: the `exotwin` commands print such an error as one
line and exit with code 2. Every other exception is a bug (see `server.cli.main`)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator


class UsageError(ValueError):
    """A problem with what the user asked for: one line, exit code 2.

    A ValueError, so that library callers of e.g. `server.serve.serve` may catch it as the
    refused argument it is."""


@contextlib.contextmanager
def user_input(what: str | None = None) -> Iterator[None]:
    """Checks of what the user typed: a ValueError raised inside is the user's, not a bug.

    Keep the block to validation (a constructor that checks ranges, an endpoint parser):
    a ValueError of real work inside it would be mistaken for bad input."""
    try:
        yield
    except UsageError:
        raise
    except ValueError as exc:
        raise UsageError(f"{what}: {exc}" if what else str(exc)) from exc
