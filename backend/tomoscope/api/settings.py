"""The one settings object of the web service (environment prefix ``TOMOSCOPE_``)."""

from __future__ import annotations

import ipaddress
from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from tomoscope.fourier.system import MAX_ASTERISM_ARCMIN

LOOPBACK_HOSTS = ("localhost", "127.0.0.1", "::1")
"""Host names served by default: a page on another name (DNS rebinding) gets 400."""


def _default_frontend_dir() -> Path:
    # The package carries the dashboard (tomoscope/frontend, a link to the top-level frontend/
    # in a source checkout, real files in an installed wheel).
    return Path(__file__).resolve().parents[1] / "frontend"


def default_state_root() -> Path:
    """The folder holding each port's default state folder (``~/.cache/tomoscope-state``)."""
    return Path.home() / ".cache" / "tomoscope-state"


class Settings(BaseSettings):
    """Settings of ``tomoscope serve``; every field can be set as ``TOMOSCOPE_<NAME>``.

    Limits are hard: a request over one gets 413 (body size) or 422 naming the field.
    """

    model_config = SettingsConfigDict(env_prefix="TOMOSCOPE_", extra="forbid")

    db_path: Path | None = Field(
        default=None, description="Error database served as 'default'; None: the shipped one."
    )
    state_dir: Path | None = Field(
        default=None,
        description="Where job results, uploads and job records are kept; None: a folder "
        "of this server's port in the user's cache, ~/.cache/tomoscope-state/port-<port>, so "
        "that servers on one machine keep their work apart unless told to share it.",
    )
    frontend_dir: Path = Field(default_factory=_default_frontend_dir)
    plotly_bundle: Literal["partial", "full"] = Field(
        default="partial",
        description="plotly.js served to the dashboard: 'partial' (frontend/vendor, the trace "
        "types the dashboard draws, 1.5 MB; the full one when that file is absent) or 'full' "
        "(the plotly wheel's, 4.8 MB).")
    host: str = "127.0.0.1"
    port: int = Field(default=8000, ge=0, le=65535)
    token: SecretStr | None = Field(
        default=None,
        description="Bearer token required by endpoints that start work or accept uploads when "
        "the server is bound to a non-loopback host.",
    )
    require_token: bool | None = Field(
        default=None, description="Force the token check on or off; None: on unless loopback."
    )
    max_body_bytes: int = Field(default=16 * 1024 * 1024, gt=0)
    max_layers: int = Field(default=1000, gt=0)
    max_profiles_per_upload: int = Field(default=20_000, gt=0)
    max_profiles_per_request: int = Field(
        default=100, gt=0, description="Profiles in one POST /tomography body (a JSON list)."
    )
    max_asterism_arcmin: float = Field(default=MAX_ASTERISM_ARCMIN, gt=0)
    max_asterisms: int = Field(default=32, gt=0, description="Asterism diameters in one job.")
    job_queue_length: int = Field(default=4, gt=0, description="Jobs queued or running at once.")
    engine_pool_size: int = Field(default=2, gt=0, description="Threads doing engine work.")
    engine_queue_length: int = Field(
        default=32, ge=0, description="Tomography requests waiting for a thread before 503."
    )
    small_upload_profiles: int = Field(
        default=500, ge=0, description="Uploads up to this size get their errors at once."
    )
    max_uploads: int = Field(default=50, gt=0, description="Uploaded databases kept.")
    cors_origins: list[str] = Field(
        default_factory=list,
        description="Other origins (scheme://host[:port]) whose pages may call the API: CORS "
        "headers for them, and their state-changing requests pass the Origin check.")
    allowed_hosts: list[str] = Field(
        default_factory=lambda: list(LOOPBACK_HOSTS),
        description="Host header values served (names or addresses, without port; "
        "'*.example.org' for its subdomains, '*' for any). Others get 400: a DNS-rebinding "
        "page cannot reach the server. The address given as 'host' is added when it is a "
        "specific one (not 0.0.0.0 or ::).")
    max_json_body_bytes: int = Field(
        default=64 * 1024, gt=0,
        description="JSON bodies of every route but POST /tomography (select, jobs) -> 413.")
    cache_max_bytes: int = Field(
        default=256 * 1024 * 1024, gt=0,
        description="Memory kept for answers computed once per database (tables, comparisons, "
        "analyses, studies) and static files' gzip forms; least recently used out first.")
    large_database_profiles: int = Field(
        default=50_000, ge=0,
        description="From this many profiles a database is 'large': GET /databases/{db}/table"
        "?points=auto sends a stratified subset of its points with the histograms of every "
        "profile, and the dashboard draws from those.")
    decimated_points: int = Field(
        default=20_000, ge=10, le=200_000,
        description="Points sent of a large database (the subset of ?points=auto, and at most "
        "this many of a zoomed window of GET /databases/{db}/points).")
    keep_alive_s: int = Field(
        default=75, gt=0,
        description="Seconds an idle keep-alive connection stays open. Longer than clients and "
        "proxies keep theirs idle (httpx and aiohttp 5-15 s, nginx 60 s), so the server never "
        "closes a connection at the moment a client reuses it (the client would see a reset).")
    max_header_bytes: int = Field(
        default=32 * 1024, ge=1024,
        description="Largest request head (request line and headers) -> 431.")
    head_timeout_s: float = Field(
        default=10.0, gt=0,
        description="Seconds a connection may take to send a request's head, from its opening "
        "or from the head's first byte; then it is closed (408 if part of a head came).")
    body_timeout_s: float = Field(
        default=120.0, gt=0,
        description="Seconds a request's body may take to arrive whole, from the end of its "
        "head (a body of max_body_bytes at 140 KB/s); then 408 and the connection closed.")
    max_connections: int = Field(
        default=1000, ge=16,
        description="Open connections at most (lowered to the descriptor limit less a "
        "margin); past it the one waiting longest for a head is closed.")

    # Work bounds (tomoscope.service.limits): estimated before any allocation, 422 beyond.
    max_request_memory_bytes: int = Field(
        default=512 * 1024**2, gt=0,
        description="Estimated peak memory of one request's engine work (tomography, studies, "
        "one chunk of a job).")
    max_request_seconds: float = Field(
        default=20.0, gt=0, description="Estimated engine time of one request.")
    max_job_seconds: float = Field(
        default=3600.0, gt=0, description="Estimated engine time of one job.")
    memory_ceiling_bytes: int = Field(
        default=2 * 1024**3, gt=0,
        description="Resident memory the server never exceeds: engine work waits (then 503) "
        "while the process and the work in flight would go over it.")

    @field_validator("cors_origins")
    @classmethod
    def _explicit_origins(cls, v: list[str]) -> list[str]:
        if "*" in v:
            raise ValueError("cors_origins: list the origins explicitly, '*' is not accepted")
        return v

    @field_validator("allowed_hosts")
    @classmethod
    def _host_names(cls, v: list[str]) -> list[str]:
        out = []
        for name in v:
            name = name.strip().lower().rstrip(".")
            if name.startswith("[") and name.endswith("]"):
                name = name[1:-1]
            if not name or "/" in name or (name != "*" and "*" in name.lstrip("*.")):
                raise ValueError(f"allowed_hosts: {name!r} is not a host name, '*.domain' or '*'")
            out.append(name)
        return out

    @property
    def served_hosts(self) -> list[str]:
        """``allowed_hosts``, and the listening address when it names one host."""
        hosts = list(self.allowed_hosts)
        bound = self.host.strip().lower().strip("[]")
        if bound and bound not in ("0.0.0.0", "::") and bound not in hosts:
            hosts.append(bound)
        return hosts

    @property
    def is_loopback(self) -> bool:
        """True when the server listens on a loopback address only."""
        if self.host == "localhost":
            return True
        try:
            return ipaddress.ip_address(self.host).is_loopback
        except ValueError:
            return False

    @property
    def token_required(self) -> bool:
        return (not self.is_loopback) if self.require_token is None else self.require_token

    def resolved_state_dir(self) -> Path:
        if self.state_dir is not None:
            return self.state_dir
        return default_state_root() / f"port-{self.port}"
