"""Where the `exotwin` commands take their configuration from: one path per setting.

- The store: `--db PATH`, else `$EXOTWIN_DB`, else `exotwin.sqlite` (every command that
  opens it).
- Zenoh: the same options on `exotwin serve` and `exotwin device`: `--zenoh-config FILE`
  (a JSON5 file in Zenoh's own format, as zenoh-python's examples take it; the TLS set-ups
  of docs/zenoh-routers.md), then `--zenoh-mode`, `--zenoh-listen`, `--zenoh-connect` on
  top of it. `--allow-remote` is needed for anything that reaches beyond loopback.
"""

from __future__ import annotations

import argparse
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from server.errors import user_input

if TYPE_CHECKING:  # Zenoh loads only for the commands that open a session
    import zenoh

    from server.transport import Mode

DEFAULT_DB = "exotwin.sqlite"
DB_ENV = "EXOTWIN_DB"


def add_db_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--db", metavar="PATH",
                        help=f"SQLite store (default ${DB_ENV}, else {DEFAULT_DB})")


def db_path(given: str | None) -> Path:
    """The store a command opens: `--db`, else $EXOTWIN_DB, else exotwin.sqlite."""
    return Path(given or os.environ.get(DB_ENV) or DEFAULT_DB)


def add_zenoh_arguments(parser: argparse.ArgumentParser) -> None:
    """The Zenoh options, the same on every command that opens a Zenoh session."""
    group = parser.add_argument_group(
        "Zenoh", "default: peer mode, loopback only, no multicast scouting")
    group.add_argument("--zenoh-config", metavar="FILE",
                       help="a Zenoh config file (.json5); the options below override it")
    group.add_argument("--zenoh-mode", "--mode", dest="zenoh_mode",
                       choices=("peer", "client"), help="peer (default) or client of a router")
    group.add_argument("--zenoh-listen", "--listen", dest="zenoh_listen", action="append",
                       default=[], metavar="EP",
                       help="endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable)")
    group.add_argument("--zenoh-connect", "--connect", dest="zenoh_connect",
                       action="append", default=[], metavar="EP",
                       help="endpoint to connect to, a peer or router (repeatable)")
    parser.add_argument("--allow-remote", action="store_true",
                        help="permit reaching beyond this machine: a non-loopback address or "
                             "endpoint, multicast scouting")


@dataclass(frozen=True)
class ZenohOptions:
    """What the Zenoh options asked for; `config()` turns it into a checked zenoh.Config."""

    config_file: str | None = None
    mode: Mode | None = None
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> ZenohOptions:
        return cls(args.zenoh_config, args.zenoh_mode, tuple(args.zenoh_listen),
                   tuple(args.zenoh_connect))

    def config(self, *, allow_remote: bool = False) -> zenoh.Config:
        """The config file (if any) with the options on top; a refused one (an unreadable
        file, an endpoint beyond loopback without `allow_remote`) is a UsageError."""
        from server.transport import zenoh_config

        with user_input():
            return zenoh_config(list(self.listen) or None, list(self.connect) or None,
                                self.mode, allow_remote=allow_remote,
                                config_file=self.config_file)
