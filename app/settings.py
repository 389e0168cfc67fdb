"""Service settings: one pydantic-settings class, built once at start-up."""

from __future__ import annotations

import importlib.util
import secrets
from typing import Literal

from pydantic import Field, SecretStr, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

__all__ = ["DEFAULT_PLANNER", "PlannerName", "Settings"]

PlannerName = Literal[
    "chance_constrained",
    "expected_value",
    "sensing",
    "served",
    "pooled_expected_value",
    "pooled_served",
    "thompson",
]


DEFAULT_PLANNER: PlannerName = "pooled_served"
"""The service's planner unless ``HAILFLEET_PLANNER`` says otherwise (and the simulator's)."""


class Settings(BaseSettings):
    """Every knob of the service, read from ``HAILFLEET_*`` environment variables."""

    model_config = SettingsConfigDict(env_prefix="HAILFLEET_", extra="ignore")

    database_url: str = "sqlite:///./hailfleet.db"
    admin_token: SecretStr = Field(default_factory=lambda: SecretStr(secrets.token_urlsafe(24)))
    viewer_token: SecretStr | None = Field(
        None,
        description="a read-only token (dashboards): every read, no write; unset: none",
    )
    open_reads: bool = Field(
        False,
        description="reads need no token (every vehicle's position, the plan and the "
        "posteriors are then open to anyone who can reach the service)",
    )
    planner: PlannerName = Field(
        DEFAULT_PLANNER,
        description="how many shuttles wait where: the paper's chance_constrained, "
        "expected_value or sensing, or ours; the default serves the most hails in "
        "docs/experiments/planners",
    )
    eta: float = Field(0.9, gt=0.0, lt=1.0)
    customer_wait_s: float = Field(
        30.0,
        ge=0.0,
        description="the paper's t_wait: how long a customer waits at a node for a vehicle; "
        "the served-hails planners value exploring vehicles by it",
    )
    planner_seed: int = Field(
        0,
        ge=0,
        description="seed of the thompson planner's draws, mixed with the network and horizon, "
        "so that every replica and every replay draws the same plan",
    )
    horizon_s: float = Field(300.0, gt=0.0)
    half_life_s: float | None = Field(
        None,
        gt=0.0,
        description="forgetting: an observation weighs 2^-(age / half_life_s) at the service's "
        "clock, so that posteriors follow demand that changes through the day; unset or 'off': "
        "never forget (the paper)",
    )
    node_window_rates: bool = Field(
        True,
        description="for the planners beyond the paper's, a node's pedestrian rate learns from "
        "its observation windows too: the customers and non-customers seen there over the time "
        "watched, an empty wait included (app.engine.watched_node_rates); turn it off if "
        "waiting shuttles also report counts on the node's outgoing links, which would count "
        "the same pedestrians twice",
    )
    max_batch_items: int = Field(1000, ge=1)
    max_body_bytes: int = Field(2_000_000, ge=1024)
    group_commit_max: int = Field(
        64,
        ge=1,
        description="most observation batches and registrations committed in one transaction on"
        " SQLite (1: off)",
    )
    db_write_slots: int = Field(
        4,
        ge=1,
        le=100,
        description="PostgreSQL: write transactions one replica runs at once (its writer pool's "
        "size, the write gate's slots; SQLite has one writer); more only queue on the rows every "
        "write updates, and on a small machine cost CPU",
    )
    future_tolerance_s: float = Field(3600.0, gt=0.0)
    clock_start_s: float = Field(
        0.0,
        ge=0.0,
        description="where the event-time clock starts (it never goes back): set it to about "
        "now when the shuttles send Unix time, and raise it after a long outage; a batch more "
        "than future_tolerance_s ahead of the clock is refused, the first one included",
    )
    route_links: int = Field(5, ge=1)
    prior_link_alpha: float | None = Field(
        None,
        gt=0.0,
        description="Gamma shape of every link's rate prior; unset: derived from the network, "
        "horizon and eta by app.engine.exploring_prior, so that the first plans explore",
    )
    prior_link_beta: float = Field(
        60.0, gt=0.0, description="Gamma rate of every link's prior: seconds of observation"
    )
    prior_fraction_a: float = Field(1.0, gt=0.0)
    prior_fraction_b: float = Field(1.0, gt=0.0)
    network_seed: int = 2017
    log_level: str = "INFO"

    @field_validator("half_life_s", mode="before")
    @classmethod
    def _off(cls, value: object) -> object:
        if isinstance(value, str) and value.strip().lower() in ("", "off", "none"):
            return None
        return value

    @model_validator(mode="after")
    def _distinct_tokens(self) -> Settings:
        viewer = self.viewer_token
        for name, token in (("admin_token", self.admin_token), ("viewer_token", viewer)):
            if token is not None and not token.get_secret_value().strip():
                raise ValueError(
                    f"{name} is empty: set HAILFLEET_{name.upper()} to a secret, or unset it"
                    + (" (a random one is made)" if name == "admin_token" else " (no viewer)")
                )
        if viewer is not None and viewer.get_secret_value() == self.admin_token.get_secret_value():
            raise ValueError("viewer_token must differ from admin_token")
        return self

    @field_validator("database_url")
    @classmethod
    def _known_backend(cls, value: str) -> str:
        if not value.startswith(("sqlite", "postgresql")):
            raise ValueError("database_url must be an sqlite:// or postgresql+psycopg:// URL")
        if value.startswith("postgresql") and importlib.util.find_spec("psycopg") is None:
            raise ValueError(
                "database_url: PostgreSQL needs the psycopg driver "
                "(pip install 'hailfleet[postgres]')"
            )
        return value
