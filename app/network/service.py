"""Loading and reading networks."""

from __future__ import annotations

from typing import Any

from app.engine import Network
from app.errors import Invalid
from app.network.schemas import NetworkCreate, NetworkPublic
from app.settings import Settings
from app.store import NetworkRow, Store

__all__ = ["load_network", "public"]


def load_network(
    store: Store, settings: Settings, body: NetworkCreate | dict[str, Any]
) -> NetworkRow:
    """Validate a network with the engine and make it the current one.

    Posteriors are kept per network: a new network starts from the prior, and every vehicle's
    order is cleared until the next plan.  Vehicle positions are node indices of the old network,
    so every vehicle is unplaced until it reports its node on the new one.
    """
    data = body.model_dump(exclude_none=True) if isinstance(body, NetworkCreate) else body
    name = str(data.get("name", "network"))
    try:
        net = Network.from_dict(data, route_links=settings.route_links)
    except ValueError as exc:
        raise Invalid(str(exc), field="network") from exc
    return store.add_network(name, net)


def public(row: NetworkRow) -> NetworkPublic:
    """`row` as the API shows it."""
    return NetworkPublic(
        id=row.id,
        name=row.name,
        n_nodes=row.n_nodes,
        n_links=row.n_links,
        nodes=row.nodes,
        links=row.links,
    )
