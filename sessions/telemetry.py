"""A session's telemetry in the store: chunks of consecutive samples, written as they
come (`TelemetryWriter`) and read back whole (`read_telemetry`), bit-identical.

Layout (table `telemetry_chunks`): each chunk holds `n_samples` consecutive ticks
starting at `first_tick`, for the channels named in the chunk's JSON `channels`; `data`
is the little-endian float64 values in channel-major order (all samples of channel 0,
then of channel 1, ...): `encode_chunk` and `decode_chunk` below. The bytes are the
caller's float64 bytes, so values read back are bit-identical (NaN payloads and -0.0
included), which replay comparison relies on.
"""

from __future__ import annotations

import json
import math
import sqlite3
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from sessions.store import (
    RESERVED_CHANNELS,
    StoreError,
    check_integer,
    check_number,
    check_text,
    get_session,
    running_session,
    transaction,
)


@dataclass(frozen=True, eq=False)  # == on arrays is elementwise: compare fields yourself
class Telemetry:
    session_id: int
    control_rate_hz: float
    ticks: np.ndarray  # int64, strictly increasing
    channels: dict[str, np.ndarray]  # float64, one entry per channel, len(ticks) each

    @property
    def time_s(self) -> np.ndarray:
        return self.ticks / self.control_rate_hz

    def __len__(self) -> int:
        return len(self.ticks)


def encode_chunk(block: np.ndarray) -> bytes:
    """A (channels, samples) block as the chunk's bytes: float64 LE, channel-major."""
    return np.ascontiguousarray(block, dtype="<f8").tobytes()


def decode_chunk(data: bytes, n_channels: int, n_samples: int) -> np.ndarray:
    """The inverse of encode_chunk: a read-only (channels, samples) view of `data`."""
    return np.frombuffer(data, dtype="<f8").reshape(n_channels, n_samples)


class TelemetryWriter:
    """Buffers one session's samples and commits them as chunks.

    A chunk is committed as soon as the buffer holds `max_chunk_s` (default
    1 s) of device time at the session's control rate, when ticks jump (a
    chunk's ticks are consecutive), and on `flush()`/`close()`. So after any
    append returns, less than `max_chunk_s` of telemetry is uncommitted: that
    is what a SIGKILL can lose. Ticks must strictly increase over the session.
    """

    def __init__(
        self,
        conn: sqlite3.Connection,
        session_id: int,
        channels: Sequence[str],
        *,
        max_chunk_s: float = 1.0,
    ) -> None:
        session = running_session(conn, session_id, "write telemetry")
        names = [check_text(name, "channel name") for name in channels]
        if not names:
            raise StoreError("a telemetry writer needs at least one channel")
        if len(set(names)) != len(names):
            raise StoreError(f"duplicate channel names in {names}")
        clash = sorted(set(names) & set(RESERVED_CHANNELS))
        if clash:
            raise StoreError(f"channel names {clash} are reserved for the export columns")
        max_chunk_s = check_number(max_chunk_s, "max_chunk_s")
        if not 0 < max_chunk_s <= 1.0:
            # More than 1 s per chunk would break the durability promise.
            raise StoreError(f"max_chunk_s must be in (0, 1], got {max_chunk_s:g}")
        self.conn = conn
        self.session_id = session.id
        self.channels: tuple[str, ...] = tuple(names)
        self.chunk_samples = max(1, math.floor(session.control_rate_hz * max_chunk_s))
        self._channels_json = json.dumps(list(names))
        self._buffer = np.empty((len(names), self.chunk_samples), dtype="<f8")
        self._count = 0
        self._first_tick = 0
        last = conn.execute(
            "SELECT max(chunk_index), max(first_tick + n_samples - 1) FROM telemetry_chunks"
            " WHERE session_id = ?",
            (session.id,),
        ).fetchone()
        # Resume after chunks already stored (e.g. a writer re-created mid-session).
        self._next_chunk = 0 if last[0] is None else last[0] + 1
        if last[0] is not None:
            (stored,) = conn.execute(
                "SELECT channels FROM telemetry_chunks WHERE session_id = ? AND chunk_index = ?",
                (session.id, last[0]),
            ).fetchone()
            if json.loads(stored) != names:
                # One channel set per session keeps read_telemetry a plain table.
                raise StoreError(
                    f"session {session.id} already has telemetry with channels "
                    f"{json.loads(stored)}, not {names}"
                )
        self.last_tick: int | None = last[1]
        self.committed_samples = 0

    def _check_tick(self, tick: int) -> None:
        if self.last_tick is not None and tick <= self.last_tick:
            raise StoreError(
                f"session {self.session_id}: tick {tick} does not follow tick {self.last_tick}"
            )

    def append(self, tick: int, values: Sequence[float] | Mapping[str, float]) -> bool:
        """Add one sample; return True if this call committed a chunk."""
        tick = check_integer(tick, "tick")
        if isinstance(values, Mapping):
            try:
                values = [values[name] for name in self.channels]
            except KeyError as exc:
                raise StoreError(f"sample at tick {tick} lacks channel {exc.args[0]!r}") from None
        row = np.asarray(values, dtype="<f8")
        if row.shape != (len(self.channels),):
            raise StoreError(
                f"sample at tick {tick} has shape {row.shape}, expected ({len(self.channels)},)"
            )
        self._check_tick(tick)
        flushed = False
        if self._count == self.chunk_samples or (
            self._count and tick != self._first_tick + self._count
        ):
            flushed = self.flush()  # a full buffer is left only by a failed commit
        if not self._count:
            self._first_tick = tick
        self._buffer[:, self._count] = row
        self._count += 1
        self.last_tick = tick
        if self._count == self.chunk_samples:
            flushed = self.flush() or flushed
        return flushed

    def append_block(
        self, ticks: int | Sequence[int] | np.ndarray, data: np.ndarray | Mapping[str, Any]
    ) -> int:
        """Add N samples: `data` is (N, C) in channel order, or channel -> (N,) array.

        `ticks` is the first tick (then ticks are consecutive) or N ticks.
        Return the number of chunks committed.
        """
        if isinstance(data, Mapping):
            missing = [name for name in self.channels if name not in data]
            if missing:
                raise StoreError(f"telemetry block lacks channels {missing}")
            block = np.stack([np.asarray(data[name], dtype="<f8") for name in self.channels], 1)
        else:
            block = np.asarray(data, dtype="<f8")
        if block.ndim != 2 or block.shape[1] != len(self.channels):
            raise StoreError(
                f"telemetry block has shape {block.shape}, expected (N, {len(self.channels)})"
            )
        n = block.shape[0]
        if isinstance(ticks, int | np.integer) and not isinstance(ticks, bool):
            # consecutive ticks, one run: the device's batches, the common case
            first_tick = int(ticks)
            runs: list[tuple[int, int, int]] = [(0, n, first_tick)] if n else []
        else:
            tick_array = np.asarray(ticks)
            if tick_array.shape != (n,) or (n and tick_array.dtype.kind not in "iu"):
                raise StoreError(
                    f"ticks must be an int or {n} integers, got {tick_array.dtype} "
                    f"of shape {tick_array.shape}"
                )
            tick_array = tick_array.astype(np.int64)
            if np.any(np.diff(tick_array) <= 0):
                raise StoreError(
                    f"session {self.session_id}: ticks in a block must strictly increase")
            # runs of consecutive ticks: (start, stop, the tick at start)
            edges = [0, *(np.flatnonzero(np.diff(tick_array) != 1) + 1).tolist(), n]
            runs = [(a, b, int(tick_array[a]))
                    for a, b in zip(edges, edges[1:], strict=False) if b > a]
        if n == 0:
            return 0
        self._check_tick(runs[0][2])
        chunks = 0
        if self._count == self.chunk_samples:  # left full by a failed commit
            chunks += self.flush()
        # Copy each run into the buffer chunk by chunk.
        for start, stop, first in runs:
            if self._count and first != self._first_tick + self._count:
                chunks += self.flush()
            offset = first - start  # tick of row i is offset + i
            while start < stop:
                if not self._count:
                    self._first_tick = offset + start
                take = min(stop - start, self.chunk_samples - self._count)
                self._buffer[:, self._count : self._count + take] = block[start : start + take].T
                self._count += take
                start += take
                self.last_tick = offset + start - 1
                if self._count == self.chunk_samples:
                    chunks += self.flush()
        return chunks

    @property
    def buffered_samples(self) -> int:
        return self._count

    def flush(self) -> bool:
        """Commit the buffered samples as one chunk; return False if there were none."""
        if not self._count:
            return False
        data = encode_chunk(self._buffer[:, : self._count])
        with transaction(self.conn):
            self.conn.execute(
                "INSERT INTO telemetry_chunks (session_id, chunk_index, first_tick, n_samples,"
                " channels, data) VALUES (?, ?, ?, ?, ?, ?)",
                (
                    self.session_id,
                    self._next_chunk,
                    self._first_tick,
                    self._count,
                    self._channels_json,
                    data,
                ),
            )
        self._next_chunk += 1
        self.committed_samples += self._count
        self._count = 0
        return True

    def close(self) -> None:
        self.flush()

    def __enter__(self) -> TelemetryWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        # Flush on error too: the samples already appended are real measurements.
        self.close()


def read_telemetry(conn: sqlite3.Connection, session_id: int, since_tick: int = 0
                   ) -> Telemetry:
    """A session's whole telemetry (or its committed samples from tick `since_tick`, the
    repetition just done of a running session): ticks and channel -> float64 array,
    bit-identical."""
    session = get_session(conn, session_id)
    rows = conn.execute(
        "SELECT chunk_index, first_tick, n_samples, channels, data FROM telemetry_chunks"
        " WHERE session_id = ? AND first_tick + n_samples > ? ORDER BY chunk_index",
        (session.id, since_tick),
    ).fetchall()
    names: list[str] | None = None
    ticks, blocks = [], []
    for index, first_tick, n, channels_text, data in rows:
        chunk_names = json.loads(channels_text)
        if names is None:
            names = chunk_names
        elif chunk_names != names:
            raise StoreError(
                f"session {session.id}: chunk {index} has channels {chunk_names}, "
                f"earlier chunks {names}"
            )
        if len(data) != 8 * n * len(chunk_names):
            raise StoreError(
                f"session {session.id}: chunk {index} holds {len(data)} bytes, "
                f"expected {8 * n * len(chunk_names)}"
            )
        ticks.append(np.arange(first_tick, first_tick + n, dtype=np.int64))
        blocks.append(decode_chunk(data, len(chunk_names), n))
    if names is None:
        return Telemetry(session.id, session.control_rate_hz, np.empty(0, np.int64), {})
    # concatenate copies out of the read-only blob buffers, so callers may
    # modify the arrays; asarray converts to native order on big-endian hosts.
    matrix = np.concatenate(blocks, axis=1)
    all_ticks = np.concatenate(ticks)
    skip = int(np.searchsorted(all_ticks, since_tick))  # of the first chunk read
    channels = {name: np.asarray(matrix[i, skip:], dtype=np.float64)
                for i, name in enumerate(names)}
    return Telemetry(session.id, session.control_rate_hz, all_ticks[skip:], channels)
