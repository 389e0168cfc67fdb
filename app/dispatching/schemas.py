"""Assignment, plan and posterior read bodies."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from app.vocabulary import OrderKind

__all__ = [
    "ASSIGNMENT_EXAMPLES",
    "AssignmentPublic",
    "CounterPublic",
    "ForecastPublic",
    "LinkPosteriorPublic",
    "NodePosteriorPublic",
    "PlanPublic",
    "PriorPublic",
]


def _example(example: dict[str, Any]) -> ConfigDict:
    return ConfigDict(json_schema_extra={"examples": [example]})


_HORIZON = {"horizon": 0, "horizon_start": 0.0, "horizon_end": 300.0}
_ORDER = {"vehicle_id": "v3c9a1f02b7d4", **_HORIZON}
ASSIGNMENT_EXAMPLES: dict[str, dict[str, Any]] = {
    "wait": {
        "summary": "wait at a node for hails",
        "value": {**_ORDER, "kind": "wait", "node": "n21", "route": [], "version": 1},
    },
    "route": {
        "summary": "drive an exploration route",
        "value": {
            **_ORDER,
            "kind": "route",
            "node": None,
            "route": ["n01->n02", "n02->n03", "n03->n10"],
            "version": 2,
        },
    },
    "serve": {
        "summary": "carrying a customer",
        "value": {**_ORDER, "kind": "serve", "node": None, "route": [], "version": 3},
    },
    "idle": {
        "summary": "no position on the current network yet",
        "value": {**_ORDER, "kind": "idle", "node": None, "route": [], "version": 0},
    },
}
"""Named examples of :class:`AssignmentPublic`, one per kind of order."""


class AssignmentPublic(BaseModel):
    """What a vehicle should do now."""

    model_config = _example(ASSIGNMENT_EXAMPLES["wait"]["value"])

    vehicle_id: str
    horizon: int = Field(description="index of the planning horizon (event time // horizon)")
    horizon_start: float = Field(description="event time the horizon starts, seconds")
    horizon_end: float = Field(description="event time it ends, seconds")
    kind: OrderKind = Field(
        description="wait at `node`; drive `route`; carrying a customer; or no position yet"
    )
    node: str | None = Field(None, description="the node to wait at (`kind` wait)")
    route: list[str] = Field(default_factory=list, description="link ids, in order")
    version: int = Field(description="increases whenever the vehicle's order changes")


class PriorPublic(BaseModel):
    """The prior every link's rate and node's fraction posterior starts from."""

    model_config = _example(
        {"link_alpha": 0.0154, "link_beta": 60.0, "fraction_a": 1.0, "fraction_b": 1.0}
    )

    link_alpha: float = Field(description="Gamma shape of each link's pedestrian rate")
    link_beta: float = Field(description="Gamma rate, seconds of observation")
    fraction_a: float = Field(description="Beta a of each node's customer fraction")
    fraction_b: float = Field(description="Beta b")


class PlanPublic(BaseModel):
    """One planning horizon's plan: how many vehicles wait at which node."""

    model_config = _example(
        {
            **_HORIZON,
            "planner": "chance_constrained",
            "eta": 0.9,
            "vehicles": {"n21": 1, "n05": 2},
            "objective": 2.0,
            "compute_ms": 50.9,
            "prior": {
                "link_alpha": 0.0154,
                "link_beta": 60.0,
                "fraction_a": 1.0,
                "fraction_b": 1.0,
            },
            "pooled_prior": None,
            "half_life_s": None,
        }
    )

    horizon: int = Field(description="index of the planning horizon (event time // horizon)")
    horizon_start: float
    horizon_end: float
    planner: str = Field(description="the planner in force (HAILFLEET_PLANNER)")
    eta: float | None = Field(
        description="the chance constraint's confidence (HAILFLEET_ETA); null for planners "
        "without one"
    )
    vehicles: dict[str, int] = Field(description="vehicles to keep waiting, by node id")
    objective: float = Field(description="the planner's objective for this plan")
    compute_ms: float = Field(description="milliseconds the plan took to compute")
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
    """A link's pedestrian rate: its Gamma(alpha, beta) posterior."""

    model_config = _example(
        {
            "link": "n00->n01",
            "alpha": 3.62,
            "beta": 74.5,
            "mean": 0.0486,
            "variance": 0.000653,
            "pedestrians": 2.0,
            "observed_s": 14.5,
            "last_count_time": 124.0,
        }
    )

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
    """A node's demand: the pedestrian rate of its outgoing links summed (a Gamma(alpha, beta)
    of the same mean and variance), updated with the pedestrians seen at the node over the time
    it was watched (unless HAILFLEET_NODE_WINDOW_RATES is off), and the Beta(a, b) posterior of
    the fraction of them who hail."""

    model_config = _example(
        {
            "node": "n00",
            "alpha": 5.19,
            "beta": 68.58,
            "rate_mean": 0.0757,
            "rate_variance": 0.0011,
            "a": 1.0,
            "b": 2.0,
            "fraction_mean": 0.333,
            "expected_customers": 7.57,
            "customers": 0.0,
            "non_customers": 1.0,
            "observed_s": 10.0,
            "evidence_time": 124.0,
            "evidence_age_s": 16.0,
        }
    )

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
    observed_s: float = Field(
        0.0,
        description="seconds the node was watched, each instant once however many shuttles "
        "watched it (weighted likewise)",
    )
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
    """A node's predictive distribution of customers over one horizon."""

    model_config = _example(
        {
            "node": "n00",
            "horizon_s": 300.0,
            "pmf": [0.1013, 0.0936, 0.0861, 0.0788, 0.0718],
            "cdf": [0.1013, 0.195, 0.2811, 0.3599, 0.4317],
            "evidence_age_s": 16.0,
            "half_life_s": None,
        }
    )

    node: str
    horizon_s: float = Field(description="the horizon, seconds")
    pmf: list[float] = Field(description="P(k customers) for k = 0 .. max_count")
    cdf: list[float] = Field(description="P(at most k customers) for k = 0 .. max_count")
    evidence_age_s: float | None = Field(
        None,
        description="how old the node's newest evidence is (see NodePosteriorPublic); null: "
        "the forecast is the prior's",
    )
    half_life_s: float | None = Field(None, description="the forgetting in force, as in the plan")


class CounterPublic(BaseModel):
    """Hails served at one node in one planning horizon."""

    model_config = _example({"node": "n01", "horizon": 0, "served": 1})

    node: str
    horizon: int = Field(description="index of the planning horizon")
    served: int = Field(description="customers picked up")
