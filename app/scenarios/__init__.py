"""Ready-made scenarios: networks and settings of the paper's experiments."""

from __future__ import annotations

from app.scenarios.mit_tech_square import (
    MIT_TECH_SQUARE_ATTRIBUTION,
    mit_tech_square_network,
    mit_tech_square_network_data,
)
from app.scenarios.paper_campus import (
    PAPER_CAMPUS_HORIZON_S,
    PAPER_CAMPUS_ROUTE_LINKS,
    PAPER_CAMPUS_VEHICLES,
    paper_campus_network,
    paper_campus_network_data,
)

__all__ = [
    "MIT_TECH_SQUARE_ATTRIBUTION",
    "PAPER_CAMPUS_HORIZON_S",
    "PAPER_CAMPUS_ROUTE_LINKS",
    "PAPER_CAMPUS_VEHICLES",
    "mit_tech_square_network",
    "mit_tech_square_network_data",
    "paper_campus_network",
    "paper_campus_network_data",
]
