"""Zenoh user/password credentials for the server and its devices: `exotwin zenoh-credentials`.

Zenoh's own authentication (`transport/auth/usrpwd`) decides who gets a session: a side
with a dictionary of `user:password` lines checks every peer it meets against it, and a
peer with no password or a wrong one gets no session at all, so it can neither put
commands nor receive telemetry. The folder holds

- `users.txt`: the dictionary (the server's user and the device user);
- `server.json5`: the server's Zenoh config (its user and password, the dictionary);
- `device.json5`: a device's Zenoh config (the device user and password, the dictionary).

Both configs check the peer, so either side may be the one that listens. One device user
serves every device: a holder of `device.json5` (or of `users.txt`) can act as any device
or as the server; what it protects against is a peer without the files.

Both configs are in Zenoh's own format for `--zenoh-config` and keep our defaults (peer
mode, no multicast scouting, endpoints from the command line). Every file is 0600 in a
0700 folder; passwords come from `secrets`.
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import zenoh

SERVER_USER = "exotwin-server"
DEVICE_USER = "exotwin-device"
PASSWORD_BYTES = 24  # 192 bits, as URL-safe text (no ':' to confuse the dictionary)
DICTIONARY = "users.txt"
SERVER_CONFIG = "server.json5"
DEVICE_CONFIG = "device.json5"


@dataclass(frozen=True)
class ZenohCredentials:
    """Where the credential files are: pass `server_config` to the server's
    `--zenoh-config`, `device_config` to each device's."""

    folder: Path

    @property
    def dictionary(self) -> Path:
        return self.folder / DICTIONARY

    @property
    def server_config(self) -> Path:
        return self.folder / SERVER_CONFIG

    @property
    def device_config(self) -> Path:
        return self.folder / DEVICE_CONFIG

    def complete(self) -> bool:
        return all(p.is_file() for p in (self.dictionary, self.server_config,
                                         self.device_config))


def credentials_folder_for(db: Path) -> Path:
    """The private folder next to the store where `exotwin serve` keeps its credentials."""
    return db.parent / f"{db.name}.zenoh"


def ensure_credentials(folder: Path, *, renew: bool = False) -> ZenohCredentials:
    """The credentials in `folder`, generated (fresh random passwords) when any file is
    missing or `renew` is set; existing complete ones are reused so that devices
    configured with them keep working."""
    creds = ZenohCredentials(folder)
    if creds.complete() and not renew:
        return creds
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    os.chmod(folder, 0o700)
    server_password = secrets.token_urlsafe(PASSWORD_BYTES)
    device_password = secrets.token_urlsafe(PASSWORD_BYTES)
    _write_private(creds.dictionary,
                   f"{SERVER_USER}:{server_password}\n{DEVICE_USER}:{device_password}\n")
    dictionary = creds.dictionary.resolve()
    _write_private(creds.server_config, _config_text(SERVER_USER, server_password, dictionary))
    _write_private(creds.device_config, _config_text(DEVICE_USER, device_password, dictionary))
    return creds


def require_credentials(conf: zenoh.Config, credentials: ZenohCredentials) -> None:
    """Make a server config (endpoints already set) check its peers with `credentials`."""
    import zenoh

    auth = zenoh.Config.from_file(str(credentials.server_config)).get_json("transport/auth")
    conf.insert_json5("transport/auth", auth)


def _config_text(user: str, password: str, dictionary: Path) -> str:
    # Both roles check the other: whichever side listens (the server for the demo devices,
    # a device started with --zenoh-listen) refuses a peer that does not log in.
    usrpwd = {"user": user, "password": password, "dictionary_file": str(dictionary)}
    config = {"mode": "peer", "listen": {"endpoints": []}, "connect": {"endpoints": []},
              "scouting": {"multicast": {"enabled": False}},
              "transport": {"auth": {"usrpwd": usrpwd}}}
    return ("// exotwin Zenoh credentials (secret: keep 0600). Endpoints come from the "
            "command line.\n" + json.dumps(config, indent=2) + "\n")


def _write_private(path: Path, text: str) -> None:
    """Write `text` to a new 0600 file, then move it over `path` (never readable by others,
    never half-written)."""
    part = path.with_name(path.name + ".part")
    part.unlink(missing_ok=True)
    fd = os.open(part, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text)
    os.replace(part, path)


# --------------------------------------------------------------------------- command line


def add_credentials_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", metavar="DIR", default="zenoh-credentials",
                        help="folder for the files (default ./zenoh-credentials)")
    parser.add_argument("--renew", action="store_true",
                        help="new passwords even if the folder holds credentials")


def credentials_command(args: argparse.Namespace) -> int:
    creds = ensure_credentials(Path(args.out), renew=args.renew)
    print(json.dumps({"server_config": str(creds.server_config),
                      "device_config": str(creds.device_config),
                      "dictionary": str(creds.dictionary)}))
    return 0
