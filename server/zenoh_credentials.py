"""Zenoh logins and access rules for the server and each device: `exotwin zenoh-credentials`.

Zenoh's own authentication (`transport/auth/usrpwd`) decides who gets a session: the
listening side checks every peer that connects against its dictionary of `user:password`
lines, and a peer with no password or a wrong one gets no session at all. Zenoh's access
control (`access_control`, server/zenoh_acl.py) then decides, per logged-in user, which
keys it may use: the server's user everything, device X's user only X's own keys. The
folder holds

- `users.txt`: the dictionary (the server's user and one user per device);
- `server.json5`: the server's Zenoh config when the devices connect to it (its login,
  the dictionary, the rules);
- `router.json5`: the same dictionary and rules for a `zenohd` router between sites, and
  `server-client.json5`: the server's login as the router's client (no rules of its own:
  the router enforces them, and a client's rules would match its router link, which has
  no user name on the client's side, and so deny everything);
- `devices/<device id>.json5`: one device's config, its own login and nothing else.

The rules are enforced where the devices log in: the server's listener (peer mode, the
default) or a router. A device config holds no dictionary, so its holder learns no other
password; such a device connects out and does not listen (a listener would let in anyone).

Device users are `exotwin-device-<id>` (from `--device`) and `exotwin-demo-<id>` (the
demo devices of `exotwin serve`, replaced at each start). Every file is 0600 in a 0700
folder; passwords come from `secrets`; configs keep our defaults (peer mode, no multicast
scouting, endpoints from the command line). A running server reads them at start only.
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from server.errors import user_input
from server.protocol import validate_id
from server.zenoh_acl import access_control

if TYPE_CHECKING:
    import zenoh

SERVER_USER = "exotwin-server"
DEVICE_USER_PREFIX = "exotwin-device-"
DEMO_USER_PREFIX = "exotwin-demo-"
PASSWORD_BYTES = 24  # 192 bits, as URL-safe text (no ':' to confuse the dictionary)
DICTIONARY = "users.txt"
SERVER_CONFIG = "server.json5"
ROUTER_CONFIG = "router.json5"
SERVER_CLIENT_CONFIG = "server-client.json5"
DEVICES = "devices"


@dataclass(frozen=True)
class ZenohCredentials:
    """Where the credential files are: pass `server_config` to the server's
    `--zenoh-config`, `device_config(id)` to that device's."""

    folder: Path

    @property
    def dictionary(self) -> Path:
        return self.folder / DICTIONARY

    @property
    def server_config(self) -> Path:
        return self.folder / SERVER_CONFIG

    @property
    def router_config(self) -> Path:
        return self.folder / ROUTER_CONFIG

    @property
    def server_client_config(self) -> Path:
        return self.folder / SERVER_CLIENT_CONFIG

    def device_config(self, device_id: str) -> Path:
        return self.folder / DEVICES / f"{validate_id(device_id, 'device id')}.json5"

    def logins(self) -> dict[str, str]:
        """The dictionary, user -> password (empty if there is none)."""
        if not self.dictionary.is_file():
            return {}
        lines = self.dictionary.read_text(encoding="utf-8").splitlines()
        return dict(line.split(":", 1) for line in lines if ":" in line)

    def device_ids(self) -> dict[str, str]:
        """User -> device id, for every device user in the dictionary."""
        return {user: _device_id(user) for user in self.logins() if _device_id(user)}

    def complete(self) -> bool:
        files = [self.dictionary, self.server_config, self.router_config,
                 self.server_client_config]
        files += [self.device_config(i) for i in self.device_ids().values()]
        return SERVER_USER in self.logins() and all(p.is_file() for p in files)


def _device_id(user: str) -> str:
    for prefix in (DEVICE_USER_PREFIX, DEMO_USER_PREFIX):
        if user.startswith(prefix):
            return user[len(prefix):]
    return ""


def credentials_folder_for(db: Path) -> Path:
    """The private folder next to the store where `exotwin serve` keeps its credentials."""
    return db.parent / f"{db.name}.zenoh"


def ensure_credentials(folder: Path, devices: Iterable[str] = (), *,
                       demo: Iterable[str] | None = None,
                       renew: bool = False) -> ZenohCredentials:
    """The credentials in `folder` with a login for each of `devices` (and, if `demo` is
    given, exactly those demo devices: the previous ones are removed). Existing logins are
    kept, so that devices configured with them keep working, unless `renew` is set; the
    files are rewritten only when something changed or is missing."""
    creds = ZenohCredentials(folder)
    logins = {} if renew else creds.logins()
    wanted = {DEVICE_USER_PREFIX + validate_id(d, "device id") for d in devices}
    if demo is not None:
        demo_users = {DEMO_USER_PREFIX + validate_id(d, "device id") for d in demo}
        logins = {u: p for u, p in logins.items()
                  if not u.startswith(DEMO_USER_PREFIX) or u in demo_users}
        wanted |= demo_users
    before = dict(logins)
    for user in [SERVER_USER, *sorted(wanted)]:
        logins.setdefault(user, secrets.token_urlsafe(PASSWORD_BYTES))
    if logins == before and creds.complete():
        return creds
    _write_all(creds, logins)
    return creds


def _write_all(creds: ZenohCredentials, logins: dict[str, str]) -> None:
    folder = creds.folder
    for path in (folder, folder / DEVICES):
        path.mkdir(mode=0o700, parents=True, exist_ok=True)
        os.chmod(path, 0o700)
    _write_private(creds.dictionary, "".join(f"{u}:{p}\n" for u, p in logins.items()))
    dictionary = str(creds.dictionary.resolve())
    devices = {u: _device_id(u) for u in logins if _device_id(u)}
    rules = access_control(SERVER_USER, devices)
    _write_private(creds.server_config, _config_text("peer", {
        "user": SERVER_USER, "password": logins[SERVER_USER],
        "dictionary_file": dictionary}, rules))
    _write_private(creds.router_config, _config_text("router", {
        "dictionary_file": dictionary}, rules))
    _write_private(creds.server_client_config, _config_text("client", {
        "user": SERVER_USER, "password": logins[SERVER_USER]}))
    for user, device_id in devices.items():
        _write_private(creds.device_config(device_id), _config_text("peer", {
            "user": user, "password": logins[user]}))
    kept = {creds.device_config(d).name for d in devices.values()}
    for stale in (folder / DEVICES).glob("*.json5"):
        if stale.name not in kept:
            stale.unlink()


def require_credentials(conf: zenoh.Config, credentials: ZenohCredentials) -> None:
    """Make a server config (endpoints already set) check its peers' logins and apply the
    access rules of `credentials`; as a router's client it only logs in (the router
    enforces the rules, see the module docstring)."""
    import zenoh

    from server.transport import session_mode

    if session_mode(conf) == "client":
        ours = zenoh.Config.from_file(str(credentials.server_client_config))
        conf.insert_json5("transport/auth", ours.get_json("transport/auth"))
        return
    ours = zenoh.Config.from_file(str(credentials.server_config))
    for part in ("transport/auth", "access_control"):
        conf.insert_json5(part, ours.get_json(part))


def _config_text(mode: str, usrpwd: dict[str, str],
                 rules: dict[str, Any] | None = None) -> str:
    config: dict[str, Any] = {
        "mode": mode, "listen": {"endpoints": []}, "connect": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"auth": {"usrpwd": usrpwd}}}
    if rules is not None:
        config["access_control"] = rules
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
    parser.add_argument("--device", metavar="ID", action="append", default=[],
                        help="a device id to give its own login (repeatable); devices "
                             "already in the folder keep theirs")
    parser.add_argument("--renew", action="store_true",
                        help="new passwords for everyone, even if the folder holds some")


def credentials_command(args: argparse.Namespace) -> int:
    with user_input():  # a device id that is no key chunk is a one-line error
        devices = [validate_id(d, "device id") for d in args.device]
    creds = ensure_credentials(Path(args.out), devices, renew=args.renew)
    print(json.dumps({"server_config": str(creds.server_config),
                      "router_config": str(creds.router_config),
                      "server_client_config": str(creds.server_client_config),
                      "dictionary": str(creds.dictionary),
                      "devices": {d: str(creds.device_config(d))
                                  for d in sorted(creds.device_ids().values())}}))
    return 0
