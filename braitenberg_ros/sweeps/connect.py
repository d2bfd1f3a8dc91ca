# SPDX-License-Identifier: Apache-2.0
"""Connect to a running Dask scheduler within a deadline, whatever answers on the port.

``distributed.Client(address, timeout=...)`` bounds the TCP connection but trusts the
peer: an HTTP server on the port never sends the Dask handshake and the client waits past
its timeout; a peer that sends other bytes makes it read a frame length from them and
allocate that much (3 EiB: a ``MemoryError`` traceback).  :func:`connect_scheduler`
therefore first reads the scheduler's handshake itself, with the deadline on every step
and a bound on its size, and only then hands the address to ``Client`` with the time
that is left; the client's own start runs in a thread the caller stops waiting for at the
deadline.  The whole connection, handshake included, takes at most ``timeout`` seconds
(plus a fraction of a second); every failure is a :class:`~.spec.SweepError` naming the
address and what answered.

The handshake (distributed's ``comm/tcp.py`` and ``comm/core.py``): on accepting a
connection, a scheduler writes one message first: an 8-byte little-endian length, then
that many bytes of frames (``protocol.utils.pack_frames``) holding the msgpack of its
``handshake_info`` (``{"compression": ..., "python": ..., "pickle-protocol": ...}``).
"""

from __future__ import annotations

import math
import socket
import struct
import threading
import time
from typing import Any
from urllib.parse import urlsplit

from .spec import SweepError

__all__ = ["MAX_HANDSHAKE_BYTES", "check_timeout", "connect_scheduler", "probe_scheduler"]

#: Largest first message accepted from a scheduler (its handshake is ~100 bytes).
MAX_HANDSHAKE_BYTES = 1 << 16


def check_timeout(timeout: float, what: str = "--connect-timeout") -> float:
    """Return ``timeout`` as a float if it is a finite number of seconds > 0, else raise."""
    try:
        value = float(timeout)
    except (TypeError, ValueError):
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise SweepError(f"{what} {timeout!r}: must be a finite number of seconds > 0")
    return value


def _host_port(address: str) -> tuple[str, int] | None:
    """(host, port) of a ``tcp://host:port`` or ``host:port`` address; None for other schemes."""
    text = address if "://" in address else f"tcp://{address}"
    parts = urlsplit(text)
    if parts.scheme != "tcp":
        return None
    try:
        port = parts.port
    except ValueError:
        port = None
    if not parts.hostname or port is None:
        raise SweepError(f"--scheduler {address}: not an address tcp://HOST:PORT")
    return parts.hostname, port


def _recv_exactly(sock: socket.socket, n: int, deadline: float) -> bytes:
    buf = bytearray()
    while len(buf) < n:
        left = deadline - time.monotonic()
        if left <= 0:
            raise TimeoutError
        sock.settimeout(left)
        chunk = sock.recv(n - len(buf))
        if not chunk:
            raise ConnectionResetError("the peer closed the connection")
        buf += chunk
    return bytes(buf)


def _decode_handshake(data: bytes) -> Any:
    from distributed.protocol import loads
    from distributed.protocol.utils import unpack_frames

    frames, missing = unpack_frames(data, partial=True)
    if missing:
        raise ValueError("frames announced but not sent")
    return loads(frames, deserialize=False)


def probe_scheduler(address: str, timeout: float) -> None:
    """Read a Dask handshake from ``address`` within ``timeout`` seconds, or raise.

    Raises
    ------
    SweepError
        Nothing listens (refused, unreachable), nothing arrives in time (an HTTP server,
        a silent peer), or what arrives is not a Dask handshake (too long, not frames,
        not the handshake's keys) -- each naming the address.
    """
    hp = _host_port(address)
    if hp is None:  # tls://, ws://, inproc://: only the deadline of connect_scheduler
        return
    deadline = time.monotonic() + timeout
    try:
        with socket.create_connection(hp, timeout=timeout) as sock:
            head = _recv_exactly(sock, 8, deadline)
            (size,) = struct.unpack("<Q", head)
            if size > MAX_HANDSHAKE_BYTES:
                raise SweepError(
                    f"--scheduler {address}: not a Dask scheduler (its first message "
                    f"announces {size} bytes; a Dask handshake is under "
                    f"{MAX_HANDSHAKE_BYTES} bytes)"
                )
            body = _recv_exactly(sock, size, deadline)
    except TimeoutError:
        raise SweepError(
            f"--scheduler {address}: cannot connect within {timeout:g} s: no Dask handshake "
            "arrived (nothing answers, or what listens there is not a Dask scheduler, e.g. "
            "an HTTP server)"
        ) from None
    except OSError as exc:
        raise SweepError(
            f"--scheduler {address}: cannot connect within {timeout:g} s "
            f"({type(exc).__name__}: {exc})"
        ) from None
    try:
        info = _decode_handshake(body)
    except Exception as exc:  # noqa: BLE001 - any decoding failure: not Dask
        info = exc
    if not isinstance(info, dict) or not {"compression", "python"} <= set(info):
        raise SweepError(
            f"--scheduler {address}: not a Dask scheduler (its first message is "
            f"not a Dask handshake: {str(info)[:80]!r})"
        )


def connect_scheduler(address: str, timeout: float) -> Any:
    """Return a ``distributed.Client`` of the scheduler at ``address``, within ``timeout`` s.

    :func:`probe_scheduler` first, then ``Client(address)`` with the time left, in a thread
    that is given up on at the deadline (a Dask peer that is not a scheduler, e.g. a
    worker, may accept the handshake and then never answer the client).

    Raises
    ------
    SweepError
        Naming the address, on any failure or at the deadline.
    """
    timeout = check_timeout(timeout)
    start = time.monotonic()
    probe_scheduler(address, timeout)
    left = max(timeout - (time.monotonic() - start), 0.1)
    result: dict[str, Any] = {}

    def connect() -> None:
        from distributed import Client

        try:
            result["client"] = Client(address, timeout=left)
        except BaseException as exc:  # noqa: BLE001 - handed to the waiting thread
            result["error"] = exc

    worker = threading.Thread(target=connect, name="dask-connect", daemon=True)
    worker.start()
    worker.join(left + 0.5)
    if worker.is_alive():
        raise SweepError(
            f"--scheduler {address}: cannot connect within {timeout:g} s: the "
            "peer answered the Dask handshake but not as a scheduler (a worker?)"
        )
    if "error" in result:
        exc = result["error"]
        raise SweepError(
            f"--scheduler {address}: cannot connect within {timeout:g} s "
            f"({type(exc).__name__}: {exc})"
        ) from None
    return result["client"]
