"""API models more than one router answers with (each router keeps the models only it uses):
a session as listed, its data link, where control of a UAV station went, a user account."""

from __future__ import annotations

from datetime import datetime

from pydantic import ConfigDict, Field

from uastb.portal.deps import ApiModel
from uastb.portal.roles import Role


class DataLinkOut(ApiModel):
    """The session's data link: down while an endpoint has no XMPP session (its server died
    and is being restarted); commands then answer no_answer with ``reason``."""

    up: bool
    down_since_s: float | None = Field(None, description="sim time it went down")
    endpoints_down: list[str] = Field(default_factory=list, description='e.g. ["gcs", "uav2"]')
    reason: str | None = Field(None, description='"data link down since mm:ss"')


class SessionOut(ApiModel):
    """A training session as listed (no secrets: positions name users, nothing more)."""

    id: int
    name: str
    scenario: str
    owner: str
    state: str
    practice: bool
    time_scale: float
    transport: str
    sim_time_s: float
    uavs: list[int]
    positions: dict[str, str]
    handoff_requests: dict[str, list[str]] = Field(
        default_factory=dict, description='seat ("vehicle_operator:3") → users asking for it'
    )
    error: str | None = None
    data_link: DataLinkOut | None = None


class ControlOut(ApiModel):
    """Where control of one UAV station went (STANAG #1 release/request, answered by #21)."""

    uav: int
    station: int = Field(description="0 the air vehicle, 1 its payload")
    holder: str | None = Field(description='who should hold it: a user, or "gcs"')
    result: str = Field(description='"granted", "pending" (session not running), or why not')


class UserOut(ApiModel):
    """A user as the API shows it (no credentials of any kind)."""

    model_config = ConfigDict(from_attributes=True)
    name: str
    role: Role
    disabled: bool
    created_at: datetime
