"""The dispatch engine: the paper's demand model and planners, pure and vectorised.

No web framework, database, files, wall clock or global random state: randomness comes in as a
``numpy.random.Generator``.  Units are metres and seconds.
"""

from app.engine._arrivals import arrival_cdf, arrival_pmf
from app.engine._pooling import anchored_beliefs, pooled_prior
from app.engine._priors import exploring_prior
from app.engine._progress import route_ahead, route_done
from app.engine._served import (
    HailModel,
    RateGrid,
    explorer_value,
    hail_model,
    posterior_grid,
    served_cost,
)
from app.engine.assignment import Assignment, VehicleKind, assign_vehicles
from app.engine.dispatch import (
    PAPER_PLANNERS,
    PLANNERS,
    POOLED_PLANNERS,
    Forecast,
    Plan,
    Planner,
    StepResult,
    forecast,
    plan_allocation,
    plan_step,
    planning_prior,
)
from app.engine.exploration import plan_exploration, route_gains, variance_reduction
from app.engine.network import Network, Speeds, grid_network, random_city_network
from app.engine.planning import (
    allocate,
    allocation_cost,
    chance_cost_matrix,
    expected_value_cost,
    oracle_cost,
    sensing_plan,
)
from app.engine.posterior import (
    Beliefs,
    Prior,
    beta_mean_var,
    gamma_mean_var,
    node_rates,
    update_fractions,
    update_link_rates,
    watched_node_rates,
)

__all__ = [
    "PAPER_PLANNERS",
    "PLANNERS",
    "POOLED_PLANNERS",
    "Assignment",
    "Beliefs",
    "Forecast",
    "HailModel",
    "Network",
    "Plan",
    "Planner",
    "Prior",
    "RateGrid",
    "Speeds",
    "StepResult",
    "VehicleKind",
    "allocate",
    "allocation_cost",
    "anchored_beliefs",
    "arrival_cdf",
    "arrival_pmf",
    "assign_vehicles",
    "beta_mean_var",
    "chance_cost_matrix",
    "expected_value_cost",
    "explorer_value",
    "exploring_prior",
    "forecast",
    "gamma_mean_var",
    "grid_network",
    "hail_model",
    "node_rates",
    "oracle_cost",
    "plan_allocation",
    "plan_exploration",
    "plan_step",
    "planning_prior",
    "pooled_prior",
    "posterior_grid",
    "random_city_network",
    "route_ahead",
    "route_done",
    "route_gains",
    "sensing_plan",
    "served_cost",
    "update_fractions",
    "update_link_rates",
    "variance_reduction",
    "watched_node_rates",
]
