"""Server settings: one frozen object, from defaults, the environment and flags.

Environment: WORKCELL_TOKEN (the bearer token), WORKCELL_DATA_DIR (where
recordings go). Flags override both (see `server.main`)."""

from __future__ import annotations

import ipaddress
import math
import os
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

REPO = Path(__file__).resolve().parent.parent
SCENARIO_DIR = REPO / "scenarios"
STATIC_DIR = REPO / "web_static"


def user_data_dir() -> Path:
    """The default data folder: the user's, never the source tree
    ($XDG_DATA_HOME/workcell-twin, else ~/.local/share/workcell-twin)."""
    base = os.environ.get("XDG_DATA_HOME", "").strip()
    return (Path(base) if base else Path.home() / ".local" / "share") / "workcell-twin"


DEFAULT_DATA_DIR = user_data_dir()

Port = Annotated[int, Field(ge=0, le=65535)]

#: the most worker processes one campaign job may have
MAX_CAMPAIGN_PROCESSES = 64


def is_loopback(host: str) -> bool:
    """True for addresses that only this machine can reach (127.0.0.0/8, ::1, localhost)."""
    h = host.strip().strip("[]").lower()
    if h == "localhost" or h.endswith(".localhost"):
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False


class Settings(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    host: str = "127.0.0.1"
    port: Port = 8000
    viewer: bool = Field(True, description="start the 3D viewer (viser) beside the API")
    viewer_host: str = Field("127.0.0.1", description="the 3D viewers' bind address; they have no token, so "
                                                      "they stay on loopback unless this says otherwise")
    viewer_port: Port = Field(8080, description="0 picks a free port")
    estop_port: Port | None = Field(
        None, description="the stop line's port (server.hosting.stopline: the e-stop on a listener and threads of "
                          "its own); 0 picks a free one; None opens none (`workcell serve` opens it on the API's "
                          "port + 1 unless told otherwise)")
    scenario: str = "paper-1993"
    scenario_dir: Path = SCENARIO_DIR
    seed: Annotated[int, Field(ge=0)] = 0
    time_scale: float | Literal["instant"] = Field(
        1.0, description="simulated seconds per wall second while pacing motions; 'instant' does not wait")
    token: str | None = Field(None, description="bearer token required for POST/DELETE (WORKCELL_TOKEN)")
    data_dir: Path = Field(default_factory=user_data_dir, description="recordings go to data_dir/recordings")
    static_dir: Path | None = STATIC_DIR
    history: Annotated[int, Field(ge=1, le=1_000_000)] = 20_000
    max_jobs: Annotated[int, Field(ge=1, le=100_000)] = 1000
    max_queued_jobs: Annotated[int, Field(ge=1, le=10_000)] = Field(
        64, description="jobs queued or running at once (429 with Retry-After beyond)")
    job_ttl_s: Annotated[float, Field(gt=0, le=30 * 86_400)] = Field(
        3600.0, description="a finished job is forgotten this long after it ended")
    campaign_workers: Annotated[int, Field(ge=1, le=16)] = Field(
        2, description="campaign and sweep jobs that run at once (more wait their turn)")
    campaign_processes: Annotated[int, Field(ge=1, le=MAX_CAMPAIGN_PROCESSES)] = Field(
        default_factory=lambda: min(os.cpu_count() or 1, MAX_CAMPAIGN_PROCESSES),
        description="worker processes each campaign or sweep job runs its chunks in (default: the number of "
                    "cores); the server's own process runs none, so the API and the 3D view keep their time. "
                    "Each of the campaign_workers jobs running at once has its own")
    max_campaign_trials: Annotated[int, Field(ge=1, le=10_000_000)] = Field(
        1_000_000, description="most trials per row a campaign request may ask for")
    recordings_max_bytes: Annotated[int, Field(ge=1 << 20)] | None = Field(
        5 << 30, description="retention: the oldest recordings go while the folder holds more (None: no limit)")
    recordings_max_age_days: Annotated[float, Field(gt=0)] | None = Field(
        None, description="retention: recordings older than this go (None: no limit)")
    allow_hosts: tuple[str, ...] = Field(
        (), description="Host names the API answers to besides the loopback names and `host` (DNS rebinding)")
    allow_origins: tuple[str, ...] = Field(
        (), description="other page origins (host:port) that may send state-changing requests")
    max_body_bytes: Annotated[int, Field(ge=1024, le=1 << 30)] = Field(
        1 << 20, description="largest request body accepted (413 beyond)")
    max_event_streams: Annotated[int, Field(ge=1, le=100_000)] = Field(
        2000, description="event-stream (SSE) clients served at once (503 with Retry-After beyond)")
    max_connections: Annotated[int, Field(ge=16, le=1_000_000)] = Field(
        4096, description="open connections to the API at once; beyond, a new one is answered 503 with "
                          "Retry-After and closed (server.hosting.door)")
    header_timeout_s: Annotated[float, Field(gt=0, le=600)] = Field(
        10.0, description="a connection must send a request's whole headers within this (else it is closed)")
    idle_timeout_s: Annotated[float, Field(gt=0, le=3600)] = Field(
        10.0, description="a connection that sends nothing this long, between requests or within a body, is "
                          "closed")
    max_motion_s: Annotated[float, Field(gt=0, le=86_400)] = Field(
        600.0, description="a commanded motion (a jog) planned to take longer than this is refused")

    @field_validator("time_scale")
    @classmethod
    def _scale(cls, v):
        if v != "instant" and not (math.isfinite(v) and v > 0):
            raise ValueError("time_scale must be a positive number or 'instant'")
        return v

    @field_validator("token")
    @classmethod
    def _token(cls, v):
        if v is not None and not v.strip():
            return None
        return v

    @property
    def instant(self) -> bool:
        return self.time_scale == "instant"

    @property
    def loopback(self) -> bool:
        return is_loopback(self.host)

    def check_exposure(self) -> str | None:
        """Why the server must not start with these settings, or None."""
        if not self.loopback and not self.token:
            return (f"refusing to listen on {self.host!r}, which is not a loopback address, without a "
                    "bearer token: set WORKCELL_TOKEN or pass --token")
        return None

    @classmethod
    def from_env(cls, env: dict[str, str] | None = None, **overrides) -> Settings:
        """Defaults, then WORKCELL_TOKEN / WORKCELL_DATA_DIR, then `overrides` (None values ignored)."""
        env = os.environ if env is None else env
        values: dict = {}
        if env.get("WORKCELL_TOKEN"):
            values["token"] = env["WORKCELL_TOKEN"]
        if env.get("WORKCELL_DATA_DIR"):
            values["data_dir"] = Path(env["WORKCELL_DATA_DIR"])
        values.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**values)
