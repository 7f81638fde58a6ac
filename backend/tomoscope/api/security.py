"""The API's security: the headers of every answer, the hosts and origins it answers, and the
checks each route declares (the bearer token for engine work, a bounded body), made before the
route reads its body or runs.

A route that runs the engine (or starts or stops work that does) declares so where it is
declared, with ``dependencies=[ENGINE_WORK]`` (or :data:`LARGE_ENGINE_WORK` for the ones whose
bodies may be up to ``max_body_bytes``); a router whose every route does may declare it for all
of them, at ``APIRouter(dependencies=...)`` or ``include_router(..., dependencies=...)``.
:class:`RouteGuard`, the schema's token marks and the tests read those declarations (from the
routes and what their routers were included with): they are the one list.
"""

from __future__ import annotations

import hmac
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any
from urllib.parse import urlsplit

from fastapi import APIRouter, Depends, FastAPI, HTTPException
from fastapi.routing import APIRoute
from starlette.datastructures import Headers
from starlette.routing import compile_path
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from tomoscope.api.http import SAFE_METHODS, BodySizeLimit, app_path, send_json
from tomoscope.api.settings import Settings

# The dashboard loads only its own scripts (no inline script, no other origin). 'unsafe-eval' is
# there for plotly.js: its WebGL traces (scattergl) compile their shaders' glue code with
# Function(). Styles may be inline: plotly.js and Swagger UI set them at run time.
CONTENT_SECURITY_POLICY = (
    "default-src 'self'; script-src 'self' 'unsafe-eval'; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data: blob:; font-src 'self' data:; connect-src 'self'; "
    "worker-src 'self' blob:; object-src 'none'; base-uri 'none'; frame-ancestors 'none'; "
    "form-action 'self'"
)
SECURITY_HEADERS = [
    (b"content-security-policy", CONTENT_SECURITY_POLICY.encode()),
    (b"x-content-type-options", b"nosniff"),
    (b"referrer-policy", b"no-referrer"),
    (b"x-frame-options", b"DENY"),
    (b"cross-origin-opener-policy", b"same-origin"),
    (b"cross-origin-resource-policy", b"same-origin"),
    (b"permissions-policy", b"camera=(), microphone=(), geolocation=()"),
]


class SecurityHeaders:
    """Adds :data:`SECURITY_HEADERS` to every HTTP response."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                names = {k.lower() for k, _ in message.get("headers", [])}
                extra = [(k, v) for k, v in SECURITY_HEADERS if k not in names]
                message["headers"] = [*message.get("headers", []), *extra]
            await send(message)

        await self.app(scope, receive, send_with_headers)


@dataclass(frozen=True)
class Guarded:
    """What a route declares of itself for :class:`RouteGuard` (as a dependency that does
    nothing: the checks run before FastAPI reads the body)."""

    large_body: bool = False
    """Its body may be up to ``max_body_bytes`` (every other body: ``max_json_body_bytes``)."""

    def __call__(self) -> None:
        return None


ENGINE_WORK = Depends(Guarded())
"""The route runs the engine, or starts or stops work that does: off loopback it needs the
bearer token; a GET that does is refused when a browser says another site sends it."""
LARGE_ENGINE_WORK = Depends(Guarded(large_body=True))
""":data:`ENGINE_WORK` whose body may be up to ``max_body_bytes`` (a profile file, a batch)."""


IncludedRouter = tuple[APIRouter, Sequence[Any]]
"""A router and the dependencies it is included with."""


def declared(route: APIRoute, included_with: Sequence[Any] = ()) -> Guarded | None:
    """What ``route`` declared with :data:`ENGINE_WORK` / :data:`LARGE_ENGINE_WORK` (or its
    router, where it was included), or None."""
    for dep in (*included_with, *route.dependencies):
        marker = getattr(dep, "dependency", None)
        if isinstance(marker, Guarded):
            return marker
    return None


def token_refusal(settings: Settings, authorization: str | None) -> HTTPException | None:
    """Why a request with this ``Authorization`` header may not run the engine, or None.

    Off loopback (or with ``require_token``) the request needs ``Authorization: Bearer
    <token>``: 401 without it or with another token, 403 when the server has no token (it then
    accepts no work at all).
    """
    if not settings.token_required:
        return None
    if settings.token is None:
        return HTTPException(403, "this server accepts no work: no token is configured")
    expected = "Bearer " + settings.token.get_secret_value()
    if not hmac.compare_digest((authorization or "").encode(), expected.encode()):
        return HTTPException(401, "missing or wrong bearer token", {"WWW-Authenticate": "Bearer"})
    return None


def host_and_port(header: str | None) -> tuple[str, str] | None:
    """Host (lower-case, without IPv6 brackets or a final dot) and port ('' if none) of a
    ``Host`` header; None when it is not one."""
    h = (header or "").strip().lower()
    if h.startswith("["):
        end = h.find("]")
        rest = h[end + 1:] if end > 0 else "?"
        if rest and not (rest[0] == ":" and rest[1:].isdigit()):
            return None
        name, port = h[1:end], rest[1:]
        if not re.fullmatch(r"[0-9a-f:.]+", name):
            return None
        return name, port
    name, sep, port = h.partition(":")
    if sep and not port.isdigit():
        return None
    name = name.rstrip(".")
    if not re.fullmatch(r"[a-z0-9._-]+", name):
        return None
    return name, port


def host_name(header: str | None) -> str | None:
    """The host of a ``Host`` header without its port (see :func:`host_and_port`)."""
    hp = host_and_port(header)
    return None if hp is None else hp[0]


def host_allowed(name: str, allowed: Iterable[str]) -> bool:
    for a in allowed:
        if a == "*" or a == name or (a.startswith("*.") and name.endswith(a[1:])):
            return True
    return False


def _authority(host: str, port: str) -> str:
    host = f"[{host}]" if ":" in host else host
    return host if port in ("", "80", "443") else f"{host}:{port}"


def origin_authority(origin: str) -> str | None:
    """``host[:port]`` of an http(s) origin (default ports left out), None for anything else
    (``null``, other schemes, malformed)."""
    try:
        parts = urlsplit(origin.strip().lower())
        port = parts.port
    except ValueError:
        return None
    if parts.scheme not in ("http", "https") or not parts.hostname or parts.path not in ("", "/"):
        return None
    return _authority(parts.hostname, "" if port is None else str(port))


def host_authority(header: str | None) -> str | None:
    """``host[:port]`` of a ``Host`` header, in the form :func:`origin_authority` gives."""
    hp = host_and_port(header)
    return None if hp is None else _authority(*hp)


class HostAllowList:
    """400 for a request whose ``Host`` is not one the server is meant to be reached by.

    A page of another site can make a browser send requests to a loopback server by having its
    own name resolve to 127.0.0.1 (DNS rebinding); the browser then sends that name as Host.
    """

    def __init__(self, app: ASGIApp, allowed: list[str]) -> None:
        self.app = app
        self.allowed = allowed

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] in ("http", "websocket"):
            hosts = [v for k, v in scope.get("headers", ()) if k == b"host"]
            if len(hosts) > 1:
                # which one a proxy or a cache took is anyone's guess: neither is trusted
                if scope["type"] == "http":
                    await send_json(send, 400, f"{len(hosts)} Host headers: a request has one")
                else:
                    await send({"type": "websocket.close", "code": 1008})
                return
            host = Headers(scope=scope).get("host")
            name = host_name(host)
            if name is None or not host_allowed(name, self.allowed):
                if scope["type"] == "http":
                    await send_json(send, 400, f"host {host!r} is not served here (the "
                                    "server's allowed_hosts: TOMOSCOPE_ALLOWED_HOSTS)")
                else:
                    await send({"type": "websocket.close", "code": 1008})
                return
        await self.app(scope, receive, send)


class OriginPolicy:
    """Which origins may send state-changing requests: the server's own (the ``Origin``
    header names the host and port of the ``Host`` header) and those of ``cors_origins``.

    A request without ``Origin`` (curl, the Python clients) passes unless ``Sec-Fetch-Site``
    says a browser sends it for another site.
    """

    def __init__(self, cors_origins: list[str]) -> None:
        self.allowed = {o.strip().lower().rstrip("/") for o in cors_origins}

    def refusal(self, headers: Headers) -> str | None:
        """Why the request is refused, or None."""
        origin = headers.get("origin")
        if origin is None:
            if headers.get("sec-fetch-site") == "cross-site":
                return "cross-site request refused"
            return None
        if origin.strip().lower().rstrip("/") in self.allowed:
            return None
        own = host_authority(headers.get("host"))
        if own is not None and origin_authority(origin) == own:
            return None
        return (f"request from origin {origin!r} refused: only the server's own pages and "
                "cors_origins (TOMOSCOPE_CORS_ORIGINS) may send it")


class OriginCheck:
    """403 for a state-changing request (anything but GET, HEAD, OPTIONS) that a browser sends
    from another origin (:class:`OriginPolicy`): a web page the user visits cannot make the
    server work."""

    def __init__(self, app: ASGIApp, policy: OriginPolicy) -> None:
        self.app = app
        self.policy = policy

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http" and scope["method"] not in SAFE_METHODS:
            why = self.policy.refusal(Headers(scope=scope))
            if why is not None:
                await send_json(send, 403, why)
                return
        await self.app(scope, receive, send)


@dataclass(frozen=True)
class RoutePolicy:
    """What is checked before one operation runs."""

    operation_id: str
    path: re.Pattern[str]
    methods: frozenset[str]
    token: bool
    max_body_bytes: int | None
    engine_get: bool


def route_policies(routers: Iterable[IncludedRouter], prefix: str, settings: Settings
                   ) -> list[RoutePolicy]:
    """The policies of the routes of ``routers`` mounted at ``prefix``: the token and, for GETs,
    the cross-site check where a route declares :data:`ENGINE_WORK`; a body bound on every
    route that takes a body."""
    out = []
    for router, included_with in routers:
        for route in router.routes:
            if isinstance(route, APIRoute):
                policy = _policy(route, included_with, prefix, settings)
                if policy is not None:
                    out.append(policy)
    return out


def _policy(route: APIRoute, included_with: Sequence[Any], prefix: str, settings: Settings
            ) -> RoutePolicy | None:
    guarded = declared(route, included_with)
    methods = frozenset(route.methods or ())
    has_body = bool(methods - SAFE_METHODS - {"DELETE"})
    max_body = (None if not has_body or (guarded is not None and guarded.large_body)
                else settings.max_json_body_bytes)
    token = guarded is not None
    if not (token or max_body is not None):
        return None
    regex, _, _ = compile_path(prefix + route.path)
    return RoutePolicy(route.operation_id or route.name, regex, methods, token, max_body,
                       token and "GET" in methods)


class RouteGuard:
    """The checks of :class:`RoutePolicy`, made before the route reads its body or runs.

    Off loopback the token (401/403); a bounded body (413) for routes that take small JSON
    bodies, so that decoding and validating them costs the event loop little; for the GETs that
    run the engine, a browser request another site made (``Sec-Fetch-Site: cross-site``) is
    refused unless its origin is in ``cors_origins``.
    """

    def __init__(self, app: ASGIApp, settings: Settings, policies: list[RoutePolicy],
                 origins: OriginPolicy) -> None:
        self.app = app
        self.settings = settings
        self.policies = policies
        self.origins = origins
        self._limited = {p.max_body_bytes: BodySizeLimit(app, p.max_body_bytes)
                         for p in policies if p.max_body_bytes is not None}

    def match(self, method: str, path: str) -> RoutePolicy | None:
        for p in self.policies:
            if method in p.methods and p.path.match(path):
                return p
        return None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        path = app_path(scope)
        method = "GET" if scope["method"] == "HEAD" else scope["method"]
        policy = self.match(method, path)
        if policy is None:
            await self.app(scope, receive, send)
            return
        headers = Headers(scope=scope)
        if policy.engine_get and headers.get("sec-fetch-site") == "cross-site" \
                and self.origins.refusal(headers) is not None:
            await send_json(send, 403, "cross-site request refused: this route runs the engine")
            return
        if policy.token:
            refusal = token_refusal(self.settings, headers.get("authorization"))
            if refusal is not None:
                await send_json(send, refusal.status_code, refusal.detail,
                                (refusal.headers or {}).items())
                return
        if policy.max_body_bytes is not None:
            await self._limited[policy.max_body_bytes](scope, receive, send)
            return
        await self.app(scope, receive, send)


def document_token(app: FastAPI, policies: list[RoutePolicy]) -> None:
    """The schema says which operations need the bearer token (when this server asks for it)."""
    guarded = {p.operation_id for p in policies if p.token}
    openapi = app.openapi

    def schema() -> dict[str, Any]:
        if app.openapi_schema is not None:
            return app.openapi_schema
        doc = openapi()
        doc.setdefault("components", {}).setdefault("securitySchemes", {})["bearerToken"] = {
            "type": "http", "scheme": "bearer",
            "description": "TOMOSCOPE_TOKEN; needed off loopback by the operations that run "
                           "the engine",
        }
        for item in doc.get("paths", {}).values():
            for op in item.values():
                if isinstance(op, dict) and op.get("operationId") in guarded:
                    op["security"] = [{"bearerToken": []}]
                    op.setdefault("responses", {}).update({
                        "401": {"description": "missing or wrong bearer token"},
                        "403": {"description": "no token configured: the server accepts no "
                                               "work"}})
        app.openapi_schema = doc
        return doc

    app.openapi = schema  # type: ignore[method-assign]
