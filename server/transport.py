"""Zenoh session configuration and a small transport interface with two implementations.

`ZenohTransport` carries the device protocol over a real Zenoh session; `InMemoryTransport`
offers the same methods with synchronous, single-threaded delivery so that headless replay
runs as fast as the CPU allows and is deterministic. Code that talks to devices should
depend only on the `Transport` protocol below.
"""

from __future__ import annotations

import ipaddress
import json
import logging
import re
import socket
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Protocol

import zenoh

from server.errors import UsageError
from server.protocol import DeviceInfo, ProtocolError, decode_info, info_key

log = logging.getLogger(__name__)

Mode = Literal["peer", "client", "router"]
DataCallback = Callable[[str, bytes], None]
LivelinessCallback = Callable[[str, bool], None]
QueryHandler = Callable[[str], bytes | None]


class Handle(Protocol):
    def close(self) -> None: ...


class Transport(Protocol):
    def publish(self, key: str, payload: bytes) -> None: ...

    def has_subscribers(self, key: str) -> bool: ...

    def subscribe(self, key_expr: str, callback: DataCallback) -> Handle: ...

    def declare_token(self, key: str) -> Handle: ...

    def subscribe_liveliness(
        self, key_expr: str, callback: LivelinessCallback, history: bool = True
    ) -> Handle: ...

    def declare_queryable(self, key: str, handler: QueryHandler) -> Handle: ...

    def query(self, selector: str, timeout_s: float = 1.0) -> list[tuple[str, bytes]]: ...

    def close(self) -> None: ...


# --------------------------------------------------------------------------- configuration

_NETWORK_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")


def _endpoint_host(endpoint: str) -> str | None:
    """Host part of 'tcp/127.0.0.1:7447#iface=lo' (None for non-IP links such as unixsock)."""
    proto, sep, rest = endpoint.partition("/")
    if not sep:
        raise ValueError(f"endpoint {endpoint!r} lacks a protocol, e.g. tcp/127.0.0.1:7447")
    if proto not in _NETWORK_PROTOCOLS:
        return None
    address = rest.split("?", 1)[0].split("#", 1)[0]
    host = address.rsplit(":", 1)[0]
    return host[1:-1] if host.startswith("[") and host.endswith("]") else host


def is_loopback_endpoint(endpoint: str) -> bool:
    host = _endpoint_host(endpoint)
    if host is None or host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a DNS name: cannot know where it resolves


def zenoh_config(
    listen: list[str] | None = None,
    connect: list[str] | None = None,
    mode: Mode | None = None,
    multicast_scouting: bool | None = None,
    *,
    allow_remote: bool = False,
    extra: dict[str, str] | None = None,
    config_file: str | Path | None = None,
) -> zenoh.Config:
    """A Zenoh config that listens and connects only where told, loopback unless allowed.

    Zenoh's defaults listen on every interface and scout by multicast, which would expose
    patient telemetry to the whole LAN. Without `config_file` the base is therefore ours:
    peer mode, listen nowhere, connect nowhere, scouting off. With it, the base is that
    JSON5 file in Zenoh's own format (the TLS and user/password set-ups of
    docs/zenoh-routers.md). The arguments given here override the base; `extra` maps
    further config paths to JSON5 text, e.g.
    {"transport/link/tls/root_ca_certificate": '"/etc/exotwin/ca.pem"'}.

    Whatever the source, the resulting configuration is checked: an endpoint off
    127.0.0.1/::1, or multicast scouting (Zenoh's default when a file does not turn it
    off), needs `allow_remote=True`.
    """
    if mode is not None and mode not in ("peer", "client", "router"):
        raise ValueError(f"mode must be peer, client or router, got {mode!r}")
    if config_file is None:
        conf = zenoh.Config()
        # Set even when empty: an unset list falls back to tcp/[::]:0 (peer) or :7447 (router).
        settings: dict[str, object] = {"mode": "peer", "listen/endpoints": [],
                                       "connect/endpoints": [],
                                       "scouting/multicast/enabled": False}
    else:
        conf = _config_from_file(config_file)
        settings = {}
    given = {"mode": mode, "listen/endpoints": listen, "connect/endpoints": connect,
             "scouting/multicast/enabled": multicast_scouting}
    settings.update({path: value for path, value in given.items() if value is not None})
    for path, value in settings.items():
        conf.insert_json5(path, json.dumps(value))
    for path, text in (extra or {}).items():
        conf.insert_json5(path, text)
    _check_reach(conf, allow_remote)
    return conf


def _config_from_file(path: str | Path) -> zenoh.Config:
    try:
        return zenoh.Config.from_file(str(path))
    except zenoh.ZError as exc:
        raise ValueError(f"Zenoh config {path}: {_one_line(exc)}") from None


def _one_line(exc: zenoh.ZError) -> str:
    """Zenoh's text spans lines and ends with its own source location: one line here."""
    return re.sub(r"\s+at \S+\.rs:\d+\.?$", "", " ".join(str(exc).split()))


def _read(conf: zenoh.Config, path: str) -> object:
    return json.loads(conf.get_json(path))


def _endpoints(value: object, mode: str) -> list[str]:
    """An endpoint list as the config holds it: a list, or (unset) a list per mode."""
    if isinstance(value, dict):
        value = value.get(mode, [])
    return [str(e) for e in value or []]  # type: ignore[union-attr]


def session_mode(conf: zenoh.Config) -> str:
    """The mode a session opened with `conf` runs in (peer when unset)."""
    return str(_read(conf, "mode") or "peer")


def listen_endpoints(conf: zenoh.Config) -> list[str]:
    """Where a session opened with `conf` listens (Zenoh's per-mode default when unset)."""
    return _endpoints(_read(conf, "listen/endpoints"), session_mode(conf))


def _check_reach(conf: zenoh.Config, allow_remote: bool) -> None:
    """Refuse what the session would reach beyond this machine unless allowed."""
    mode = session_mode(conf)
    listen = listen_endpoints(conf)
    connect = _endpoints(_read(conf, "connect/endpoints"), mode)
    if mode == "client" and listen:
        raise ValueError("a client session does not listen; give it connect endpoints")
    if mode == "client" and not connect:
        raise ValueError("a client session needs at least one connect endpoint (a router)")
    if allow_remote:
        for e in listen + connect:
            _endpoint_host(e)  # syntax check only
        return
    remote = [e for e in listen + connect if not is_loopback_endpoint(e)]
    if remote:
        raise ValueError(f"non-loopback endpoints {remote} need --allow-remote "
                         "(allow_remote=True)")
    if _read(conf, "scouting/multicast/enabled") is not False:  # unset: Zenoh scouts
        raise ValueError("multicast scouting reaches the whole network: set "
                         "scouting/multicast/enabled to false, or pass --allow-remote "
                         "(allow_remote=True)")


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port that was free a moment ago (Zenoh cannot report the port chosen by ':0')."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def tcp_endpoint(port: int, host: str = "127.0.0.1") -> str:
    return f"tcp/{host}:{port}"


# --------------------------------------------------------------------------- quality of service


@dataclass(frozen=True)
class Qos:
    congestion_control: zenoh.CongestionControl
    priority: zenoh.Priority
    express: bool


# Every publisher BLOCKs instead of DROPping. Zenoh's default DROP discards a message whose
# transmit queue has waited > 1 ms; at 1 kHz on a loaded 2-core machine that lost a few
# messages in 5000, and a recording with holes cannot reproduce a session. BLOCK makes the
# publisher wait for the queue instead (Zenoh closes the link after 5 s of blocking), so the
# publishing thread must not be the device's control loop: a device publishes from its own
# network task. Reliability is RELIABLE (retransmitted on lossy links; TCP already is).
STATE_QOS = Qos(zenoh.CongestionControl.BLOCK, zenoh.Priority.DATA, express=False)
# Commands and acks jump ahead of queued state batches and skip Zenoh's batching delay: an
# emergency stop must not wait behind telemetry.
CONTROL_QOS = Qos(zenoh.CongestionControl.BLOCK, zenoh.Priority.INTERACTIVE_HIGH, express=True)


def qos_for_key(key: str) -> Qos:
    if key.endswith("/command") or key.endswith("/ack"):
        return CONTROL_QOS
    return STATE_QOS


# --------------------------------------------------------------------------- Zenoh transport


def _guarded(callback: Callable[..., None], what: str) -> Callable[..., None]:
    # A failing callback must not take the subscriber down with it; log and carry on.
    def run(*args: object) -> None:
        try:
            callback(*args)
        except Exception:
            log.exception("callback for %s failed", what)

    return run


class _ZenohHandle:
    def __init__(self, owner: ZenohTransport, entity: object) -> None:
        self._owner = owner
        self._entity: object | None = entity

    def close(self) -> None:
        entity, self._entity = self._entity, None
        if entity is not None:
            self._owner._entities.discard(self)
            entity.undeclare()  # type: ignore[attr-defined]


class ZenohTransport:
    """The Transport interface over one Zenoh session.

    Keeps a reference to every declared entity: Zenoh undeclares publishers, subscribers,
    queryables and tokens as soon as Python garbage-collects them.
    """

    def __init__(self, session: zenoh.Session, *, owns_session: bool = True) -> None:
        self.session = session
        self._owns_session = owns_session
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._entities: set[_ZenohHandle] = set()
        self._lock = threading.Lock()

    @classmethod
    def open(cls, config: zenoh.Config) -> ZenohTransport:
        """A session on `config`. A session Zenoh refuses to open (no router answers, a
        TLS handshake or a password fails) is a UsageError: the set-up's, not a bug."""
        try:
            return cls(zenoh.open(config))
        except zenoh.ZError as exc:
            raise UsageError(f"no Zenoh session: {_one_line(exc)}") from None

    def publisher(self, key: str) -> zenoh.Publisher:
        with self._lock:
            pub = self._publishers.get(key)
            if pub is None:
                qos = qos_for_key(key)
                pub = self.session.declare_publisher(
                    key,
                    congestion_control=qos.congestion_control,
                    priority=qos.priority,
                    express=qos.express,
                    reliability=zenoh.Reliability.RELIABLE,
                )
                self._publishers[key] = pub
            return pub

    def publish(self, key: str, payload: bytes) -> None:
        self.publisher(key).put(payload)

    def has_subscribers(self, key: str) -> bool:
        """True once a subscriber for `key` is known here: publishing before that is lost.

        `Publisher.matching_status` is a MatchingStatus object (always truthy), not the bool
        the stub file announces; the flag is its `.matching`.
        """
        return bool(self.publisher(key).matching_status.matching)

    def _keep(self, entity: object) -> _ZenohHandle:
        handle = _ZenohHandle(self, entity)
        self._entities.add(handle)
        return handle

    def subscribe(self, key_expr: str, callback: DataCallback) -> Handle:
        cb = _guarded(callback, key_expr)

        def on_sample(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.PUT:
                cb(str(sample.key_expr), sample.payload.to_bytes())

        return self._keep(self.session.declare_subscriber(key_expr, on_sample))

    def declare_token(self, key: str) -> Handle:
        return self._keep(self.session.liveliness().declare_token(key))

    def subscribe_liveliness(
        self, key_expr: str, callback: LivelinessCallback, history: bool = True
    ) -> Handle:
        cb = _guarded(callback, key_expr)

        def on_sample(sample: zenoh.Sample) -> None:
            cb(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        sub = self.session.liveliness().declare_subscriber(key_expr, on_sample, history=history)
        return self._keep(sub)

    def declare_queryable(self, key: str, handler: QueryHandler) -> Handle:
        def on_query(query: zenoh.Query) -> None:
            # Dropping the query tells the querier no more replies will come.
            with query:
                try:
                    payload = handler(str(query.selector))
                except Exception as exc:
                    log.exception("queryable %s failed", key)
                    query.reply_err(f"{type(exc).__name__}: {exc}".encode())
                    return
                if payload is not None:
                    # Reply on our own concrete key: the query's may hold wildcards.
                    query.reply(key, payload)

        return self._keep(self.session.declare_queryable(key, on_query))

    def query(self, selector: str, timeout_s: float = 1.0) -> list[tuple[str, bytes]]:
        """All replies to `selector` (blocks until every queryable answered or timeout)."""
        out: list[tuple[str, bytes]] = []
        for reply in self.session.get(selector, timeout=timeout_s):
            if reply.ok is not None:
                out.append((str(reply.ok.key_expr), reply.ok.payload.to_bytes()))
            else:
                log.warning("query %s: error reply %s", selector, reply.err.payload.to_string())
        return out

    def close(self) -> None:
        for handle in list(self._entities):
            handle.close()
        with self._lock:
            for pub in self._publishers.values():
                pub.undeclare()
            self._publishers.clear()
        if self._owns_session:
            self.session.close()


# --------------------------------------------------------------------------- in-memory transport


class _MemoryHandle:
    def __init__(self, on_close: Callable[[], None]) -> None:
        self._on_close: Callable[[], None] | None = on_close

    def close(self) -> None:
        on_close, self._on_close = self._on_close, None
        if on_close is not None:
            on_close()


class InMemoryTransport:
    """Same interface as ZenohTransport; every delivery happens inside the caller's call.

    No threads and no queues: a publish returns after every matching callback ran (nested
    publishes from callbacks are delivered depth-first), so a replay is a pure function of
    the order of calls. Key matching uses Zenoh's own key-expression rules.
    """

    def __init__(self) -> None:
        self._subs: dict[int, tuple[zenoh.KeyExpr, DataCallback]] = {}
        self._live_subs: dict[int, tuple[zenoh.KeyExpr, LivelinessCallback]] = {}
        self._tokens: dict[str, int] = {}
        self._queryables: dict[int, tuple[zenoh.KeyExpr, str, QueryHandler]] = {}
        self._next_id = 0
        self._match_cache: dict[tuple[str, str], bool] = {}
        self.published = 0

    def _id(self) -> int:
        self._next_id += 1
        return self._next_id

    def _matches(self, expr: zenoh.KeyExpr, key: str) -> bool:
        cache_key = (str(expr), key)
        hit = self._match_cache.get(cache_key)
        if hit is None:
            hit = self._match_cache[cache_key] = expr.intersects(key)
        return hit

    def publish(self, key: str, payload: bytes) -> None:
        zenoh.KeyExpr(key)  # refuse what Zenoh would refuse
        payload = bytes(payload)
        self.published += 1
        for expr, callback in list(self._subs.values()):
            if self._matches(expr, key):
                callback(key, payload)

    def has_subscribers(self, key: str) -> bool:
        return any(self._matches(expr, key) for expr, _ in self._subs.values())

    def subscribe(self, key_expr: str, callback: DataCallback) -> Handle:
        sid = self._id()
        self._subs[sid] = (zenoh.KeyExpr(key_expr), callback)
        return _MemoryHandle(lambda: self._subs.pop(sid, None))

    def declare_token(self, key: str) -> Handle:
        zenoh.KeyExpr(key)
        self._tokens[key] = self._tokens.get(key, 0) + 1
        if self._tokens[key] == 1:
            self._notify_liveliness(key, True)

        def undeclare() -> None:
            self._tokens[key] -= 1
            if self._tokens[key] == 0:
                del self._tokens[key]
                self._notify_liveliness(key, False)

        return _MemoryHandle(undeclare)

    def _notify_liveliness(self, key: str, alive: bool) -> None:
        for expr, callback in list(self._live_subs.values()):
            if self._matches(expr, key):
                callback(key, alive)

    def subscribe_liveliness(
        self, key_expr: str, callback: LivelinessCallback, history: bool = True
    ) -> Handle:
        sid = self._id()
        expr = zenoh.KeyExpr(key_expr)
        self._live_subs[sid] = (expr, callback)
        if history:
            for key in sorted(self._tokens):
                if self._matches(expr, key):
                    callback(key, True)
        return _MemoryHandle(lambda: self._live_subs.pop(sid, None))

    def declare_queryable(self, key: str, handler: QueryHandler) -> Handle:
        qid = self._id()
        self._queryables[qid] = (zenoh.KeyExpr(key), key, handler)
        return _MemoryHandle(lambda: self._queryables.pop(qid, None))

    def query(self, selector: str, timeout_s: float = 1.0) -> list[tuple[str, bytes]]:
        key_expr = selector.split("?", 1)[0]
        out: list[tuple[str, bytes]] = []
        for expr, key, handler in list(self._queryables.values()):
            if self._matches(expr, key_expr):
                payload = handler(selector)
                if payload is not None:
                    out.append((key, bytes(payload)))
        return out

    def close(self) -> None:
        for key in list(self._tokens):
            del self._tokens[key]
            self._notify_liveliness(key, False)
        self._subs.clear()
        self._live_subs.clear()
        self._queryables.clear()


# --------------------------------------------------------------------------- helpers


def fetch_device_info(transport: Transport, device_id: str, timeout_s: float = 1.0) -> DeviceInfo:
    """Query a device's description; ProtocolError if it does not answer or answers badly."""
    replies = transport.query(info_key(device_id), timeout_s=timeout_s)
    if not replies:
        raise ProtocolError(f"device {device_id} did not answer its info query in {timeout_s} s")
    info = decode_info(replies[0][1])
    if info.device_id != device_id:
        raise ProtocolError(f"info of {device_id} names device {info.device_id}")
    return info
