"""Who may open the console: an access token, the `Host` allow-list and the `Origin` check,
in the manner of Jupyter Server. Pure decisions on a request's path and headers; the
network side is server/console_gate.py.

    request ─▶ Host allowed? ─▶ Origin same as Host (or absent)? ─▶ token (query, header,
               cookie) right? ─▶ let through (first visit with ?token=: 303 to the same page
               without it, the token kept as an HttpOnly cookie)

- Token: random at each start (`new_token`), or given (`--token`, `--token-file`); compared
  in constant time. Browsers keep it as a cookie named after the port, so two consoles on
  one machine do not overwrite each other's.
- Host: a DNS-rebinding page reaches 127.0.0.1 under the attacker's own name, which shows
  in `Host`. Allowed: `localhost`, loopback IP literals, and names given explicitly; with
  `allow_remote` also any IP literal (an IP literal cannot be rebound) and this machine's
  own names.
- Origin: browsers send it with every websocket upgrade. A page from anywhere else than
  this console (its Origin differs from Host) is refused, as is `Origin: null`; a client
  without Origin is not a browser page and still needs the token.
"""

from __future__ import annotations

import hmac
import ipaddress
import re
import secrets
import socket
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol
from urllib.parse import parse_qsl, urlencode, urlsplit

TOKEN_PARAMETER = "token"
TOKEN_MIN_LENGTH = 16
# URL- and cookie-safe without escaping (what secrets.token_urlsafe produces).
TOKEN_ALPHABET = re.compile(r"[A-Za-z0-9._~-]+")
LOOPBACK_NAMES = frozenset({"localhost"})


class AccessError(ValueError):
    """A token or allow-list that cannot be used (one line for the CLI)."""


def new_token() -> str:
    """A fresh random access token (256 bits)."""
    return secrets.token_urlsafe(32)


def checked_token(token: str, source: str = "--token") -> str:
    """`token` if it is long enough and URL-safe; AccessError naming `source` otherwise."""
    if len(token) < TOKEN_MIN_LENGTH:
        raise AccessError(f"{source}: an access token needs at least {TOKEN_MIN_LENGTH} "
                          f"characters, not {len(token)}")
    if not TOKEN_ALPHABET.fullmatch(token):
        raise AccessError(f"{source}: an access token may hold only letters, digits and "
                          "'.', '_', '~', '-'")
    return token


def read_token_file(path: str | Path) -> str:
    """The token in a file (its first line, surrounding blanks stripped)."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise AccessError(f"--token-file {path}: cannot read it ({exc.__class__.__name__}: "
                          f"{getattr(exc, 'strerror', None) or exc})") from exc
    lines = text.strip().splitlines()
    return checked_token(lines[0].strip() if lines else "", f"--token-file {path}")


def host_name(host_header: str) -> str:
    """The name or address in a `Host` value, lower case, without port or IPv6 brackets."""
    value = host_header.strip().lower()
    if value.startswith("["):
        return value[1:].split("]", 1)[0]
    if value.count(":") == 1:
        return value.split(":", 1)[0]
    return value  # a bare IPv6 address, or a name without port


def _ip(name: str) -> ipaddress.IPv4Address | ipaddress.IPv6Address | None:
    try:
        return ipaddress.ip_address(name)
    except ValueError:
        return None


def machine_names() -> frozenset[str]:
    """This machine's own names, allowed as `Host` when serving beyond loopback."""
    names = {socket.gethostname(), socket.getfqdn()}
    return frozenset(n.lower() for n in names if n)


class Headers(Protocol):
    """What `decide` needs of a header collection (websockets' Headers has it)."""

    def get_all(self, key: str) -> Sequence[str]: ...


@dataclass(frozen=True)
class Decision:
    """What to do with one request: `refusal` is None when it may pass; `redirect` is the
    URL to send a browser on to (its token then kept in the cookie)."""

    refusal: str | None = None
    redirect: str | None = None
    set_cookie: bool = False


@dataclass(frozen=True)
class AccessPolicy:
    """The console's access rules for one running server."""

    token: str
    port: int
    allow_remote: bool = False
    allowed_hosts: frozenset[str] = field(default_factory=frozenset)

    @classmethod
    def create(cls, token: str, port: int, *, allow_remote: bool = False,
               extra_hosts: Iterable[str] = ()) -> AccessPolicy:
        names = {h.strip().lower().strip("[]") for h in extra_hosts if h.strip()}
        if allow_remote:
            names |= machine_names()
        return cls(checked_token(token), port, allow_remote, frozenset(names))

    @property
    def cookie_name(self) -> str:
        return f"exotwin-token-{self.port}"

    def set_cookie_header(self) -> str:
        # Strict: no other site's page can make the browser send it along.
        return f"{self.cookie_name}={self.token}; Path=/; HttpOnly; SameSite=Strict"

    def host_allowed(self, host_header: str) -> bool:
        name = host_name(host_header)
        if name in LOOPBACK_NAMES or name in self.allowed_hosts:
            return True
        address = _ip(name)
        return address is not None and (address.is_loopback or self.allow_remote)

    def decide(self, path: str, headers: Headers) -> Decision:
        """The decision for a request to `path` (with its query) with these headers."""
        hosts = headers.get_all("Host")
        if len(hosts) != 1:
            return Decision("exactly one Host header is needed")
        if not self.host_allowed(hosts[0]):
            return Decision(f"Host {hosts[0]!r} is not an allowed name for this console")
        origins = headers.get_all("Origin")
        if len(origins) > 1:
            return Decision("more than one Origin header")
        if origins and not _same_origin(origins[0], hosts[0]):
            return Decision(f"Origin {origins[0]!r} is not this console")
        split = urlsplit(path)
        query = parse_qsl(split.query, keep_blank_values=True)
        from_query = [v for k, v in query if k == TOKEN_PARAMETER]
        if from_query:
            if not self._matches(from_query[-1]):
                return Decision("wrong access token")
            if _is_upgrade(headers):
                return Decision()
            rest = urlencode([(k, v) for k, v in query if k != TOKEN_PARAMETER])
            return Decision(redirect=(split.path or "/") + (f"?{rest}" if rest else ""),
                            set_cookie=True)
        if self._matches(_authorization_token(headers)) or \
                self._matches(_cookie(headers, self.cookie_name)):
            return Decision()
        return Decision("no access token: open the URL that `exotwin serve` printed")

    def _matches(self, candidate: str | None) -> bool:
        return candidate is not None and hmac.compare_digest(candidate.encode(),
                                                             self.token.encode())


def _same_origin(origin: str, host_header: str) -> bool:
    if origin.strip().lower() == "null":
        return False
    parts = urlsplit(origin.strip())
    return parts.scheme in ("http", "https") and parts.netloc.lower() == \
        host_header.strip().lower()


def _is_upgrade(headers: Headers) -> bool:
    return any(v.strip().lower() == "websocket" for v in headers.get_all("Upgrade"))


def _authorization_token(headers: Headers) -> str | None:
    """`Authorization: token <token>`, as Jupyter's clients send it."""
    for value in headers.get_all("Authorization"):
        scheme, _, credential = value.strip().partition(" ")
        if scheme.lower() == "token":
            return credential.strip()
    return None


def _cookie(headers: Headers, name: str) -> str | None:
    for value in headers.get_all("Cookie"):
        for pair in value.split(";"):
            key, _, item = pair.strip().partition("=")
            if key == name:
                return item
    return None
