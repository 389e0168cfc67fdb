"""The load tool's HTTP/1.1 client: framing, keep-alive, and each failure by its kind."""

from __future__ import annotations

import asyncio
import itertools
import socket
import struct
from collections.abc import Awaitable, Callable

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_client._http1 import (
    ConnectError,
    Connection,
    ReadError,
    ReadTimeout,
    RemoteProtocolError,
    Target,
    open_connection,
)
from tests.e2e.server import free_port

Handler = Callable[[asyncio.StreamReader, asyncio.StreamWriter], Awaitable[None]]


async def _serve(handler: Handler) -> tuple[asyncio.Server, Target]:
    server = await asyncio.start_server(handler, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    return server, Target("127.0.0.1", port, "/v1/x")


async def _read_request(reader: asyncio.StreamReader) -> tuple[bytes, bytes]:
    head = await reader.readuntil(b"\r\n\r\n")
    length = 0
    for line in head.split(b"\r\n"):
        if line.lower().startswith(b"content-length:"):
            length = int(line.split(b":")[1])
    return head, await reader.readexactly(length)


def _run(coro: Awaitable[None]) -> None:
    asyncio.run(asyncio.wait_for(coro, 10.0))  # type: ignore[arg-type]


def test_keep_alive_requests_share_one_connection() -> None:
    seen: list[tuple[bytes, bytes]] = []
    accepted = []

    async def handler(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        accepted.append(1)
        while True:
            try:
                head, body = await _read_request(reader)
            except asyncio.IncompleteReadError:
                break
            seen.append((head, body))
            reply = b'{"n": %d}' % len(seen)
            writer.write(b"HTTP/1.1 200 OK\r\nContent-Length: %d\r\n\r\n" % len(reply) + reply)
        writer.close()

    async def main() -> None:
        server, target = await _serve(handler)
        conn = await open_connection(target, timeout=5.0)
        first = await conn.request("POST", target, body=b'{"a":1}', timeout=5.0)
        second = await conn.request("GET", target, headers=b"X-Y: z\r\n", timeout=5.0)
        assert (first.status_code, first.json(), second.json()) == (200, {"n": 1}, {"n": 2})
        assert conn.reusable
        conn.close()
        server.close()
        await server.wait_closed()

    _run(main())
    assert len(accepted) == 1
    post, get = seen
    assert post[0].startswith(b"POST /v1/x HTTP/1.1\r\nHost: 127.0.0.1:")
    assert b"Content-Type: application/json\r\nContent-Length: 7\r\n" in post[0]
    assert post[1] == b'{"a":1}'
    assert get[0].startswith(b"GET /v1/x HTTP/1.1\r\n") and b"X-Y: z\r\n" in get[0]
    assert b"Content-Length" not in get[0] and get[1] == b""


def _responses() -> st.SearchStrategy[tuple[bytes, bytes, bool]]:
    """A response's bytes, its body, and whether the connection may be used again."""
    body = st.binary(max_size=300)

    def content_length(b: bytes) -> tuple[bytes, bytes, bool]:
        return b"HTTP/1.1 200 OK\r\ncontent-length: %d\r\nX: y\r\n\r\n" % len(b) + b, b, True

    def chunked(b_sizes: tuple[bytes, list[int]]) -> tuple[bytes, bytes, bool]:
        b, sizes = b_sizes
        out, at = b"HTTP/1.1 201 Created\r\nTransfer-Encoding: chunked\r\n\r\n", 0
        for size in [*sizes, len(b)]:
            piece = b[at : at + size]
            if piece:
                out += b"%x;ext=1\r\n" % len(piece) + piece + b"\r\n"
            at += len(piece)
        return out + b"0\r\nTrailer: t\r\n\r\n", b, True

    def closing(b: bytes) -> tuple[bytes, bytes, bool]:
        head = b"HTTP/1.1 200 OK\r\nConnection: close\r\nContent-Length: %d\r\n\r\n" % len(b)
        return head + b, b, False

    sizes = st.lists(st.integers(1, 64), max_size=8)
    return st.one_of(
        body.map(content_length),
        st.tuples(body, sizes).map(chunked),
        body.map(closing),
    )


@settings(max_examples=200, deadline=None)
@given(response=_responses(), cuts=st.lists(st.integers(0, 2000), max_size=6))
def test_a_response_is_read_whole_however_it_arrives(
    response: tuple[bytes, bytes, bool], cuts: list[int]
) -> None:
    """Fed in any fragments, a response is parsed to its body once, when its last byte comes."""
    raw, body, reusable = response
    conn = Connection()
    loop = asyncio.new_event_loop()
    try:
        waiter = loop.create_future()
        conn._waiter = waiter  # a request went out
        edges = sorted({min(c, len(raw)) for c in cuts} | {0, len(raw)})
        for a, b in itertools.pairwise(edges):
            assert not waiter.done(), "answered before its last byte"
            conn.data_received(raw[a:b])
        assert waiter.done()
        result = waiter.result()
        assert result.content == body
        assert result.status_code in (200, 201)
        assert conn.reusable is reusable
    finally:
        loop.close()


def test_a_body_framed_by_the_close_is_read_at_the_close() -> None:
    async def handler(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        await _read_request(reader)
        writer.write(b"HTTP/1.1 200 OK\r\n\r\nall of it")
        await writer.drain()
        writer.close()

    async def main() -> None:
        server, target = await _serve(handler)
        conn = await open_connection(target, timeout=5.0)
        response = await conn.request("GET", target, timeout=5.0)
        assert response.content == b"all of it" and not conn.reusable
        server.close()

    _run(main())


@pytest.mark.parametrize(
    ("reply", "error"),
    [
        (b"", RemoteProtocolError),  # closed without a word (a dropped response)
        (b"HTTP/1.1 200 OK\r\nContent-Length: 10\r\n\r\nhalf", RemoteProtocolError),
        (b"SSH-2.0-OpenSSH\r\n\r\n", RemoteProtocolError),
        (b"HTTP/1.1 200 OK\r\nContent-Length: many\r\n\r\n", RemoteProtocolError),
        (b"HTTP/1.1 200 OK\r\nTransfer-Encoding: chunked\r\n\r\nzz\r\n", RemoteProtocolError),
        ("reset", ReadError),
        ("silence", ReadTimeout),
    ],
)
def test_each_failure_has_its_kind(reply: bytes | str, error: type[Exception]) -> None:
    async def handler(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        await _read_request(reader)
        if reply == "silence":
            await asyncio.sleep(5.0)
            return
        if reply == "reset":
            sock = writer.get_extra_info("socket")
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
            writer.transport.abort()
            return
        assert isinstance(reply, bytes)
        writer.write(reply)
        await writer.drain()
        writer.close()

    async def main() -> None:
        server, target = await _serve(handler)
        conn = await open_connection(target, timeout=5.0)
        with pytest.raises(error):
            await conn.request("GET", target, timeout=0.5)
        assert not conn.reusable
        with pytest.raises(RemoteProtocolError):  # a broken connection takes no more requests
            await conn.request("GET", target, timeout=0.5)
        server.close()

    _run(main())


def test_nobody_listening_is_a_connect_error() -> None:
    async def main() -> None:
        with pytest.raises(ConnectError):
            await open_connection(Target("127.0.0.1", free_port(), "/"), timeout=5.0)

    _run(main())


def test_bytes_nobody_asked_for_retire_the_connection() -> None:
    conn = Connection()
    conn.data_received(b"HTTP/1.1 200 OK\r\nContent-Length: 0\r\n\r\n")
    assert not conn.reusable


@pytest.mark.parametrize(
    ("url", "target"),
    [
        ("http://127.0.0.1:8000/v1/a?b=c", Target("127.0.0.1", 8000, "/v1/a?b=c")),
        ("http://localhost", Target("localhost", 80, "/")),
        ("http://[::1]:9/x", Target("::1", 9, "/x")),
    ],
)
def test_targets_of_urls(url: str, target: Target) -> None:
    assert Target.of(url) == target


def test_a_target_that_is_not_plain_http_is_refused() -> None:
    with pytest.raises(ValueError, match="url"):
        Target.of("https://127.0.0.1/")
    assert Target("::1", 9, "/").authority == "[::1]:9"


def test_bodiless_statuses_double_framing_and_interim_responses() -> None:
    for head, reusable in (
        (b"HTTP/1.1 204 No Content\r\n\r\n", True),
        (b"HTTP/1.1 304 Not Modified\r\nContent-Length: 10\r\n\r\n", True),
    ):
        conn = Connection()
        loop = asyncio.new_event_loop()
        try:
            conn._waiter = waiter = loop.create_future()
            conn.data_received(head)
            assert waiter.done() and waiter.result().content == b""
            assert conn.reusable is reusable
        finally:
            loop.close()
    conn = Connection()
    loop = asyncio.new_event_loop()
    try:
        conn._waiter = waiter = loop.create_future()
        both = b"Content-Length: 3\r\nTransfer-Encoding: chunked\r\n\r\n2\r\nok\r\n0\r\n\r\n"
        conn.data_received(b"HTTP/1.1 200 OK\r\n" + both)
        assert waiter.result().content == b"ok" and not conn.reusable  # chunked wins; closed
        conn = Connection()
        conn._waiter = waiter = loop.create_future()
        conn.data_received(b"HTTP/1.1 100 Continue\r\n\r\n")
        assert isinstance(waiter.exception(), RemoteProtocolError)
    finally:
        loop.close()


def test_a_request_cancelled_mid_flight_retires_its_connection() -> None:
    async def handler(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        await _read_request(reader)
        await asyncio.sleep(0.3)
        writer.write(b"HTTP/1.1 200 OK\r\nContent-Length: 1\r\n\r\n1")
        await writer.drain()

    async def main() -> None:
        server, target = await _serve(handler)
        conn = await open_connection(target, timeout=5.0)
        with pytest.raises(TimeoutError):
            await asyncio.wait_for(conn.request("GET", target, timeout=5.0), 0.05)
        assert not conn.reusable  # its late answer would be taken for the next request's
        server.close()

    _run(main())


def test_bytes_after_a_whole_response_retire_the_connection() -> None:
    conn = Connection()
    loop = asyncio.new_event_loop()
    try:
        conn._waiter = waiter = loop.create_future()
        conn.data_received(b"HTTP/1.1 200 OK\r\nContent-Length: 0\r\n\r\n")
        assert waiter.done() and conn.reusable
        conn.data_received(b"HTTP/1.1 200 OK\r\n")  # before the caller took its answer
        assert not conn.reusable
    finally:
        loop.close()
