"""Ready-made scenarios: networks and settings of the paper's experiments."""

from __future__ import annotations

from app.scenarios.paper_campus import (
    PAPER_CAMPUS_HORIZON_S,
    PAPER_CAMPUS_ROUTE_LINKS,
    PAPER_CAMPUS_VEHICLES,
    paper_campus_network,
    paper_campus_network_data,
)

__all__ = [
    "PAPER_CAMPUS_HORIZON_S",
    "PAPER_CAMPUS_ROUTE_LINKS",
    "PAPER_CAMPUS_VEHICLES",
    "paper_campus_network",
    "paper_campus_network_data",
]
