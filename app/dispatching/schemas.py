"""Assignment, plan and posterior read bodies."""

from __future__ import annotations

from pydantic import BaseModel, Field

from app.vocabulary import OrderKind

__all__ = [
    "AssignmentPublic",
    "CounterPublic",
    "ForecastPublic",
    "LinkPosteriorPublic",
    "NodePosteriorPublic",
    "PlanPublic",
    "PriorPublic",
]


class AssignmentPublic(BaseModel):
    """What a vehicle should do now."""

    vehicle_id: str
    horizon: int = Field(description="index of the planning horizon (event time // horizon)")
    horizon_start: float
    horizon_end: float
    kind: OrderKind = Field(
        description="wait at `node`; drive `route`; carrying a customer; or no position yet"
    )
    node: str | None = None
    route: list[str] = Field(default_factory=list, description="link ids, in order")
    version: int


class PriorPublic(BaseModel):
    """The prior every link's rate and node's fraction posterior starts from."""

    link_alpha: float = Field(description="Gamma shape of each link's pedestrian rate")
    link_beta: float = Field(description="Gamma rate, seconds of observation")
    fraction_a: float = Field(description="Beta a of each node's customer fraction")
    fraction_b: float = Field(description="Beta b")


class PlanPublic(BaseModel):
    horizon: int
    horizon_start: float
    horizon_end: float
    planner: str
    eta: float | None
    vehicles: dict[str, int] = Field(description="vehicles to keep waiting, by node id")
    objective: float
    compute_ms: float
    prior: PriorPublic = Field(
        description="the configured prior (HAILFLEET_PRIOR_*; by default derived from the "
        "network, horizon and eta so that the first plans explore)"
    )
    pooled_prior: PriorPublic | None = Field(
        None,
        description="for the pooled planners (pooled_expected_value, pooled_served, thompson): "
        "the configured prior re-centred on the network's pooled demand as of this read, which "
        "they plan with and the posteriors are read under; null otherwise",
    )
    half_life_s: float | None = Field(
        None,
        description="the forgetting in force (HAILFLEET_HALF_LIFE_S): an observation weighs "
        "2^-(age / half_life_s) in every posterior; null: never forgotten (the paper)",
    )


class LinkPosteriorPublic(BaseModel):
    link: str
    alpha: float
    beta: float = Field(description="seconds")
    mean: float = Field(description="pedestrians per second")
    variance: float
    pedestrians: float = Field(
        description="pedestrians counted (weighted by age when forgetting is on)"
    )
    observed_s: float = Field(description="seconds observed (weighted likewise)")
    last_count_time: float | None = Field(
        None, description="event time of the newest count on the link; null: never counted"
    )


class NodePosteriorPublic(BaseModel):
    node: str
    alpha: float
    beta: float
    rate_mean: float = Field(description="pedestrians per second (Welch-Satterthwaite)")
    rate_variance: float
    a: float
    b: float
    fraction_mean: float
    expected_customers: float = Field(description="over one horizon")
    customers: float = Field(description="picked up (weighted by age when forgetting is on)")
    non_customers: float = Field(description="seen at the node (weighted likewise)")
    evidence_time: float | None = Field(
        None,
        description="event time of the node's newest evidence: a count on one of its outgoing "
        "links or a node observation; null: none yet",
    )
    evidence_age_s: float | None = Field(
        None,
        description="the service clock less evidence_time, at least 0 (a vehicle's report "
        "can be ahead of the clock); null: no evidence yet",
    )


class ForecastPublic(BaseModel):
    node: str
    horizon_s: float
    pmf: list[float]
    cdf: list[float]
    evidence_age_s: float | None = Field(
        None,
        description="how old the node's newest evidence is (see NodePosteriorPublic); null: "
        "the forecast is the prior's",
    )
    half_life_s: float | None = Field(None, description="the forgetting in force, as in the plan")


class CounterPublic(BaseModel):
    node: str
    horizon: int
    served: int
