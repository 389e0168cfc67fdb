"""The dispatcher over HTTP and WebSocket: a client of a running ``hailfleet serve``.

REST calls share one keep-alive :class:`httpx.Client`.  Each registered vehicle gets a
background thread following its ``/v1/vehicles/{id}/assignments`` WebSocket (the ``websockets``
sync client), reconnecting after a drop; :meth:`HttpTransport.pushed` drains what they received.

    transport = HttpTransport("http://127.0.0.1:8000", admin_token="change-me")
    vid = transport.register("shuttle-1")
    transport.report(vid, {"seq": 1, "event_time": 0.0, "status": {...}})
    transport.assignment(vid)
    transport.close()
"""

from __future__ import annotations

import json
import threading
import time
from typing import Any

import httpx
from websockets.exceptions import ConnectionClosed, InvalidHandshake, InvalidURI
from websockets.sync.client import ClientConnection, connect

from app.engine._validation import integer

__all__ = ["HttpTransport", "ServiceError"]

Json = dict[str, Any]

# The codes a refused WebSocket closes with: 4000 plus the REST status (4401, 4403, 4404).
_REFUSED = range(4400, 4500)
_RECV_TIMEOUT_S = 0.2
_MAX_BACKOFF_S = 2.0


class ServiceError(RuntimeError):
    """The service refused a request (a 4xx), or kept failing after every retry.

    Attributes
    ----------
    status : int or None
        The HTTP status of the last response (None when no response came at all).
    code, message, field : str or None
        The service's error body (``error``, ``message``, ``field``) when it sent one.
    """

    def __init__(
        self,
        text: str,
        *,
        status: int | None = None,
        code: str | None = None,
        message: str | None = None,
        field: str | None = None,
    ) -> None:
        super().__init__(text)
        self.status = status
        self.code = code
        self.message = message
        self.field = field


def _error_from(response: httpx.Response, what: str) -> ServiceError:
    """A :class:`ServiceError` naming the service's message and field."""
    try:
        body = response.json()
    except ValueError:
        body = None
    if isinstance(body, dict) and "message" in body:
        code, message, field = body.get("error"), str(body["message"]), body.get("field")
    else:
        code, message, field = None, response.text[:500], None
    head = f"{what}: HTTP {response.status_code}" + (f" {code}" if code else "")
    where = f" (field {field})" if field else ""
    return ServiceError(
        f"{head}: {message}{where}",
        status=response.status_code,
        code=code,
        message=message,
        field=field,
    )


def _websocket_base(url: httpx.URL) -> str:
    scheme = {"http": "ws", "https": "wss"}[url.scheme]
    return str(url.copy_with(scheme=scheme)).rstrip("/")


class _Follower(threading.Thread):
    """Follows one vehicle's assignment WebSocket until stopped or refused."""

    def __init__(
        self, transport: HttpTransport, vehicle_id: str, token: str, *, timeout: float
    ) -> None:
        super().__init__(name=f"hailfleet-ws-{vehicle_id}", daemon=True)
        self.transport = transport
        self.vehicle_id = vehicle_id
        self.url = f"{transport.websocket_base}/v1/vehicles/{vehicle_id}/assignments"
        self.headers = {"Authorization": f"Bearer {token}"}
        self.timeout = timeout
        self.stopping = threading.Event()
        self.connected = threading.Event()
        self.connection: ClientConnection | None = None

    def run(self) -> None:
        backoff = 0.05
        while not self.stopping.is_set():
            try:
                with connect(
                    self.url,
                    additional_headers=self.headers,
                    open_timeout=self.timeout,
                    close_timeout=1.0,
                    max_size=2**24,
                ) as ws:
                    self.connection = ws
                    self.connected.set()
                    backoff = 0.05
                    self._receive(ws)
            except ConnectionClosed as closed:
                if closed.rcvd is not None and closed.rcvd.code in _REFUSED:
                    self.transport._refused(self.vehicle_id, closed.rcvd.reason)
                    return
            except (OSError, TimeoutError, InvalidHandshake, InvalidURI):
                pass
            finally:
                self.connection = None
            # Reconnecting is safe: the first message after it is the current order again.
            self.stopping.wait(backoff)
            backoff = min(2 * backoff, _MAX_BACKOFF_S)

    def _receive(self, ws: ClientConnection) -> None:
        while not self.stopping.is_set():
            try:
                text = ws.recv(timeout=_RECV_TIMEOUT_S)
            except TimeoutError:
                continue
            self.transport._received(self.vehicle_id, json.loads(text))

    def stop(self) -> None:
        self.stopping.set()


class HttpTransport:
    """The :class:`~sim_client.transport.Transport` of a running ``hailfleet serve``.

    Parameters
    ----------
    url : str
        The service's base URL, ``http://`` or ``https://`` (e.g. ``http://127.0.0.1:8000``).
    admin_token : str
        The service's ``HAILFLEET_ADMIN_TOKEN``: registers vehicles, and reads when reads are
        closed.
    timeout : float, default 10.0
        Seconds for each request (and for opening a WebSocket).
    websocket : bool, default True
        Follow each registered vehicle's assignment WebSocket (else :meth:`pushed` is always
        empty).
    retries : int, default 5
        How many times a transient failure (no response, a timeout, a 5xx) is retried, with
        exponential backoff from `backoff_s` up to 2 s.
    backoff_s : float, default 0.05
        The first retry's delay, in seconds.
    """

    def __init__(
        self,
        url: str,
        *,
        admin_token: str,
        timeout: float = 10.0,
        websocket: bool = True,
        retries: int = 5,
        backoff_s: float = 0.05,
    ) -> None:
        if not isinstance(url, str):
            raise TypeError(f"url must be a str, not {type(url).__name__}")
        try:
            base = httpx.URL(url)
        except httpx.InvalidURL as exc:
            raise ValueError(f"url: not a URL: {url!r} ({exc})") from None
        if base.scheme not in ("http", "https") or not base.host:
            raise ValueError(f"url must be an http:// or https:// URL with a host, got {url!r}")
        if not isinstance(admin_token, str) or not admin_token:
            raise ValueError("admin_token must be a non-empty string")
        if not timeout > 0:
            raise ValueError(f"timeout must be positive, got {timeout!r}")
        integer(retries, "retries", allow_numpy=False)
        if not backoff_s >= 0:
            raise ValueError(f"backoff_s must be non-negative, got {backoff_s!r}")
        self.url = str(base).rstrip("/")
        self.websocket_base = _websocket_base(base)
        self.timeout = float(timeout)
        self.retries = retries
        self.backoff_s = float(backoff_s)
        self._admin = {"Authorization": f"Bearer {admin_token}"}
        self._client = httpx.Client(base_url=self.url, timeout=self.timeout)
        self._websocket = websocket
        self._tokens: dict[str, dict[str, str]] = {}
        self._followers: dict[str, _Follower] = {}
        self._lock = threading.Lock()
        self._inbox: list[Json] = []
        self._last_pushed: dict[str, tuple[Any, ...]] = {}
        self._refusals: dict[str, str] = {}
        self._closed = False

    # -- HTTP ----------------------------------------------------------------------------

    def _request(
        self,
        method: str,
        path: str,
        *,
        what: str,
        headers: dict[str, str],
        content: bytes | None = None,
        retry_unsent_only: bool = False,
    ) -> Any:
        """Send a request, retrying transient failures; the decoded JSON of a 2xx.

        With `retry_unsent_only`, only failures before the request reached the server are
        retried (for requests that are not idempotent).
        """
        if self._closed:
            raise RuntimeError("the transport is closed")
        if content is not None:
            headers = {**headers, "Content-Type": "application/json"}
        delay = self.backoff_s
        last: str = ""
        for attempt in range(self.retries + 1):
            if attempt:
                time.sleep(delay)
                delay = min(2 * delay, _MAX_BACKOFF_S)
            try:
                response = self._client.request(method, path, headers=headers, content=content)
            except (httpx.ConnectError, httpx.ConnectTimeout) as exc:
                last = f"{type(exc).__name__}: {exc}"
                continue
            except httpx.TransportError as exc:
                last = f"{type(exc).__name__}: {exc}"
                if retry_unsent_only:
                    break
                continue
            if response.status_code >= 500:
                last = f"HTTP {response.status_code}: {response.text[:200]}"
                if retry_unsent_only and response.status_code != 503:
                    break
                continue
            if response.status_code >= 400:
                raise _error_from(response, what)
            return response.json()
        raise ServiceError(f"{what}: gave up after {attempt + 1} attempts; last: {last}")

    def _vehicle_headers(self, vehicle_id: str) -> dict[str, str]:
        try:
            return self._tokens[vehicle_id]
        except KeyError:
            raise ValueError(
                f"vehicle_id {vehicle_id!r} was not registered through this transport"
            ) from None

    def network(self) -> Json:
        """The current network, as ``GET /v1/network`` returns it (nodes, links)."""
        body: Json = self._request("GET", "/v1/network", what="network", headers=self._admin)
        return body

    def register(self, name: str) -> str:
        """Register a shuttle (admin); returns its vehicle id and keeps its token.

        Only failures before the request reached the service are retried, since registering
        twice would make two vehicles.
        """
        if not isinstance(name, str) or not name:
            raise ValueError("name must be a non-empty string")
        body = self._request(
            "POST",
            "/v1/vehicles",
            what=f"register {name!r}",
            headers=self._admin,
            content=json.dumps({"name": name}).encode(),
            retry_unsent_only=True,
        )
        vehicle_id: str = body["id"]
        self._tokens[vehicle_id] = {"Authorization": f"Bearer {body['token']}"}
        if self._websocket:
            follower = _Follower(self, vehicle_id, body["token"], timeout=self.timeout)
            self._followers[vehicle_id] = follower
            follower.start()
        return vehicle_id

    def report(self, vehicle_id: str, batch: Json) -> Json:
        """Post one observation batch (``BatchCreate``); returns the ``BatchAck``.

        A transient failure is retried with the same body (and so the same ``seq``), which the
        service acknowledges as a duplicate if the batch had committed.

        Raises
        ------
        ServiceError
            On a 4xx (its message names the service's message and field), or when every
            retry failed.
        """
        if not isinstance(batch, dict) or "seq" not in batch:
            raise ValueError("batch must be a dict with a 'seq'")
        headers = self._vehicle_headers(vehicle_id)
        ack: Json = self._request(
            "POST",
            f"/v1/vehicles/{vehicle_id}/observations",
            what=f"report of vehicle {vehicle_id} batch {batch['seq']}",
            headers=headers,
            content=json.dumps(batch).encode(),
        )
        return ack

    def assignment(self, vehicle_id: str) -> Json:
        """The vehicle's current ``AssignmentPublic``."""
        headers = self._vehicle_headers(vehicle_id)
        body: Json = self._request(
            "GET",
            f"/v1/vehicles/{vehicle_id}/assignment",
            what=f"assignment of vehicle {vehicle_id}",
            headers=headers,
        )
        return body

    def plan(self) -> Json:
        """The current horizon's ``PlanPublic``."""
        body: Json = self._request("GET", "/v1/plan", what="plan", headers=self._admin)
        return body

    def node_posteriors(self) -> list[Json]:
        """Every node's ``NodePosteriorPublic``."""
        body: list[Json] = self._request(
            "GET", "/v1/posteriors/nodes", what="node posteriors", headers=self._admin
        )
        return body

    # -- WebSocket ---------------------------------------------------------------------------

    def _received(self, vehicle_id: str, order: Json) -> None:
        # A reconnect repeats the current order; a new network restarts versions (and
        # changes the order), so the key is the version together with the order itself.
        key = (
            order.get("version"),
            order.get("kind"),
            order.get("node"),
            tuple(order.get("route") or ()),
        )
        with self._lock:
            if self._last_pushed.get(vehicle_id) == key:
                return
            self._last_pushed[vehicle_id] = key
            self._inbox.append(order)

    def _refused(self, vehicle_id: str, reason: str) -> None:
        with self._lock:
            self._refusals[vehicle_id] = reason

    def pushed(self) -> list[Json]:
        """Assignments pushed over the WebSockets since the last call, oldest first.

        Never blocks.  A repeat of an order already delivered (as after a reconnect) is
        dropped.

        Raises
        ------
        ServiceError
            If the service refused a vehicle's WebSocket (a close code 44xx).
        """
        with self._lock:
            if self._refusals:
                vid, reason = next(iter(self._refusals.items()))
                raise ServiceError(
                    f"the assignment WebSocket of vehicle {vid} was refused: {reason}",
                    status=None,
                    code="policy_violation",
                    message=reason,
                )
            out, self._inbox = self._inbox, []
        return out

    def wait_connected(self, timeout: float) -> bool:
        """Wait up to `timeout` seconds until every vehicle's WebSocket has connected once."""
        deadline = time.monotonic() + timeout
        for follower in list(self._followers.values()):
            if not follower.connected.wait(max(0.0, deadline - time.monotonic())):
                return False
        return True

    def close(self) -> None:
        """Stop the WebSocket threads and close the HTTP client; idempotent."""
        if self._closed:
            return
        self._closed = True
        followers = list(self._followers.values())
        for follower in followers:
            follower.stop()
        for follower in followers:
            follower.join(self.timeout + 2.0)
        self._client.close()

    def __enter__(self) -> HttpTransport:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
