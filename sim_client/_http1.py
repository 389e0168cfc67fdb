"""A lean HTTP/1.1 client for the load tool: keep-alive connections on asyncio protocols.

The load tool runs on the machine it measures, so what it spends competes with the servers:
with :mod:`httpx` it spent some 3 ms of CPU a request on a 2-core box (nine tenths of it in
httpx, httpcore, h11 and anyio), as much as the server it measured.  This client does only
what the tool needs, on loopback: one request at a time on a connection, a JSON or empty body,
responses framed by ``Content-Length`` or chunked (or, without either, by the server closing;
none for 204 and 304), a timeout per request.  No TLS, proxies, redirects, cookies,
compression, ``HEAD``, or interim (1xx) responses, which it never asks for and refuses.

Failures raise :class:`TransportError` subclasses named as httpx names them (the tool reports
errors by kind): :class:`ConnectError`, :class:`ConnectTimeout`, :class:`ReadTimeout`,
:class:`ReadError` (the connection broke, a reset say), :class:`RemoteProtocolError` (the
server closed it without a whole response, or sent something that is not HTTP/1.1).
"""

from __future__ import annotations

import asyncio
import json
from dataclasses import dataclass
from typing import Any
from urllib.parse import urlsplit

__all__ = [
    "ConnectError",
    "ConnectTimeout",
    "Connection",
    "ReadError",
    "ReadTimeout",
    "RemoteProtocolError",
    "Response",
    "Target",
    "TransportError",
    "open_connection",
]


class TransportError(Exception):
    """A request that got no whole response."""


class ConnectError(TransportError):
    """The connection could not be opened."""


class ConnectTimeout(TransportError):
    """The connection was not opened in time."""


class ReadTimeout(TransportError):
    """No whole response came in time."""


class ReadError(TransportError):
    """The connection broke (reset, or another socket error) before a whole response."""


class RemoteProtocolError(TransportError):
    """The server closed the connection before a whole response, or broke the protocol."""


@dataclass(frozen=True)
class Target:
    """Where requests go: host and port to connect to, and the path of the request line."""

    host: str
    port: int
    path: str

    @classmethod
    def of(cls, url: str) -> Target:
        """The target of an ``http://host:port/path?query`` URL.

        >>> Target.of("http://127.0.0.1:8000/v1/plan?x=1")
        Target(host='127.0.0.1', port=8000, path='/v1/plan?x=1')
        """
        parts = urlsplit(url)
        if parts.scheme != "http" or parts.hostname is None:
            raise ValueError(f"url: http://host[:port]/path only, got {url!r}")
        path = parts.path or "/"
        if parts.query:
            path += "?" + parts.query
        return cls(parts.hostname, parts.port or 80, path)

    @property
    def authority(self) -> str:
        """The ``Host`` header's value."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{host}:{self.port}"


@dataclass(frozen=True)
class Response:
    """A response: its status and body."""

    status_code: int
    content: bytes

    def json(self) -> Any:
        """The body, parsed as JSON."""
        return json.loads(self.content)


class Connection(asyncio.Protocol):
    """One HTTP/1.1 connection, one request at a time (:func:`open_connection` opens one)."""

    def __init__(self) -> None:
        self._transport: asyncio.Transport | None = None
        self._buffer = bytearray()
        self._waiter: asyncio.Future[Response] | None = None
        self._closed = False
        self._reusable = True
        self._head: tuple[int, int, int | None, bool] | None = (
            None  # status, start, length, chunked
        )

    # -- asyncio.Protocol --------------------------------------------------------------

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        self._transport = transport

    def data_received(self, data: bytes) -> None:
        self._buffer += data
        if self._waiter is None or self._waiter.done():  # nothing asked: out of step
            self._reusable = False
        else:
            try:
                response = self._parse(eof=False)
            except RemoteProtocolError as exc:
                self._fail(exc)
                return
            if response is not None:
                self._waiter.set_result(response)

    def eof_received(self) -> bool:
        self._reusable = False
        if self._waiter is not None and not self._waiter.done():
            try:
                response = self._parse(eof=True)
            except RemoteProtocolError as exc:
                self._fail(exc)
                return False
            if response is None:
                self._fail(RemoteProtocolError("the server closed the connection mid-response"))
            else:
                self._waiter.set_result(response)
        return False  # close the transport

    def connection_lost(self, exc: Exception | None) -> None:
        self._closed = True
        self._reusable = False
        if self._waiter is not None and not self._waiter.done():
            if exc is None:
                self._fail(RemoteProtocolError("the server closed the connection mid-response"))
            else:
                self._fail(ReadError(f"{type(exc).__name__}: {exc}"))

    # -- requests ------------------------------------------------------------------------

    @property
    def reusable(self) -> bool:
        """Whether another request may go out on this connection."""
        return self._reusable and not self._closed

    async def request(
        self,
        method: str,
        target: Target,
        *,
        headers: bytes = b"",
        body: bytes | None = None,
        timeout: float,
    ) -> Response:
        """Send one request and wait for its whole response.

        `headers` are ready-made header lines (``b"Name: value\\r\\n"`` each); a `body` is sent
        as ``application/json``.
        """
        if not self.reusable or self._transport is None:
            raise RemoteProtocolError("the connection is closed")
        if self._waiter is not None:
            raise RuntimeError("one request at a time on a connection")
        head = f"{method} {target.path} HTTP/1.1\r\nHost: {target.authority}\r\n".encode()
        if body is not None:
            head += b"Content-Type: application/json\r\nContent-Length: %d\r\n" % len(body)
        loop = asyncio.get_running_loop()
        waiter: asyncio.Future[Response] = loop.create_future()
        self._waiter, self._head = waiter, None
        self._transport.write(head + headers + b"\r\n" + (body or b""))
        timer = loop.call_later(timeout, self._time_out, waiter)
        try:
            return await waiter
        finally:
            timer.cancel()
            if waiter.cancelled() or not waiter.done():
                self.close()  # cancelled mid-request: its response may still come
            self._waiter = None

    def close(self) -> None:
        """Close the connection (a request in flight fails)."""
        self._reusable = False
        if self._transport is not None:
            self._transport.close()

    def _time_out(self, waiter: asyncio.Future[Response]) -> None:
        if not waiter.done():
            self._fail(ReadTimeout("no whole response in time"))

    def _fail(self, exc: TransportError) -> None:
        waiter = self._waiter
        self.close()
        if waiter is not None and not waiter.done():
            waiter.set_exception(exc)

    def _parse(self, *, eof: bool) -> Response | None:
        """The response the buffer holds, once it is whole (None before)."""
        buf = self._buffer
        if self._head is None:
            end = buf.find(b"\r\n\r\n")
            if end < 0:
                return None
            self._head = self._read_head(bytes(buf[:end]), end + 4)
        status, start, length, chunked = self._head
        if chunked:
            chunks = _dechunk(buf, start)
            if chunks is None:
                return None
            content, used = chunks
        elif length is not None:
            if len(buf) < start + length:
                return None
            content, used = bytes(buf[start : start + length]), start + length
        elif not eof:
            return None  # framed by the close
        else:
            content, used = bytes(buf[start:]), len(buf)
        del buf[:used]
        if buf:  # bytes nobody asked for: the stream is out of step
            self._reusable = False
        return Response(status, content)

    def _read_head(self, head: bytes, start: int) -> tuple[int, int, int | None, bool]:
        lines = head.split(b"\r\n")
        parts = lines[0].split(b" ", 2)
        if len(parts) < 2 or not parts[0].startswith(b"HTTP/1.") or not parts[1].isdigit():
            raise RemoteProtocolError(f"not an HTTP/1.1 status line: {lines[0][:80]!r}")
        status = int(parts[1])
        if status < 200:
            raise RemoteProtocolError(f"an interim response ({status}), which nobody asked for")
        length: int | None = None
        chunked = False
        framings = 0
        for line in lines[1:]:
            name, sep, value = line.partition(b":")
            if not sep:
                raise RemoteProtocolError(f"not a header line: {line[:80]!r}")
            name, value = name.strip().lower(), value.strip()
            if name == b"content-length":
                if not value.isdigit():
                    raise RemoteProtocolError(f"a bad Content-Length: {value[:20]!r}")
                length = int(value)
                framings += 1
            elif name == b"transfer-encoding":
                chunked = value.lower().endswith(b"chunked")
                framings += 1
            elif name == b"connection" and value.lower() == b"close":
                self._reusable = False
        if status in (204, 304):  # no body, by definition, whatever the headers say
            return status, start, 0, False
        if (length is None and not chunked) or framings > 1:
            # Framed by the close; or framed twice (chunked wins), after which RFC 9112 has
            # the connection closed.
            self._reusable = False
        return status, start, length, chunked


def _dechunk(buf: bytearray, start: int) -> tuple[bytes, int] | None:
    """A chunked body from `start` and the bytes it used, once it is whole (None before).

    >>> _dechunk(bytearray(b"3\\r\\nabc\\r\\n0\\r\\n\\r\\n"), 0)
    (b'abc', 13)
    >>> _dechunk(bytearray(b"3\\r\\nab"), 0) is None
    True
    """
    out = bytearray()
    at = start
    while True:
        eol = buf.find(b"\r\n", at)
        if eol < 0:
            return None
        size_text = bytes(buf[at:eol]).split(b";", 1)[0].strip()
        try:
            size = int(size_text, 16)
        except ValueError:
            raise RemoteProtocolError(f"a bad chunk size: {size_text[:20]!r}") from None
        at = eol + 2
        if size == 0:
            while True:  # trailer lines, then the empty line
                eol = buf.find(b"\r\n", at)
                if eol < 0:
                    return None
                if eol == at:
                    return bytes(out), eol + 2
                at = eol + 2
        if len(buf) < at + size + 2:
            return None
        out += buf[at : at + size]
        at += size + 2


async def open_connection(target: Target, *, timeout: float) -> Connection:
    """A new connection to `target`'s host and port."""
    loop = asyncio.get_running_loop()
    try:
        async with asyncio.timeout(timeout):
            _transport, protocol = await loop.create_connection(
                Connection, target.host, target.port
            )
    except TimeoutError:
        raise ConnectTimeout(f"no connection to {target.authority} in time") from None
    except OSError as exc:
        raise ConnectError(f"{target.authority}: {exc}") from exc
    return protocol
