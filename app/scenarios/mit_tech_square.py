"""The ``mit-tech-square`` scenario: a real street network at the north-east edge of MIT.

The network is imported from an OpenStreetMap extract of Tech Square, Cambridge MA (bounds
42.3626..42.3659 N, 71.0939..71.0891 W, about 400 m x 370 m; the test fixture
``test/tech_square.osm`` of the public repository yeesian/OpenStreetMapParser.jl, edits dated
2007-2014) by the product's own importer (:mod:`app.osm`), clipped to the extract's bounds,
simplified to junctions and cut to its largest strongly connected part.  It is shipped as the
package data file ``mit_tech_square.json``, made with::

    hailfleet network import-osm mit_tech_square.osm --name mit-tech-square \\
        -o app/scenarios/mit_tech_square.json

Node ids are OSM node ids, coordinates are metres east and north of the bounds' centre.  The
result has 46 nodes and 97 directed links: 65 street links (Main St, Vassar St, Galileo Galilei
Way, Broadway, Portland St and service roads; one-way where OSM says so) and 32 shared path
links (footways and a cycleway, both ways).

Data (c) OpenStreetMap contributors, Open Database License 1.0
(:data:`MIT_TECH_SQUARE_ATTRIBUTION`); the file's ``name`` carries the same attribution.

Examples
--------
>>> net = mit_tech_square_network()
>>> net.n_nodes, net.n_links
(46, 97)
>>> int(net.link_is_street.sum()), int((~net.link_is_street).sum())
(65, 32)
"""

from __future__ import annotations

import json
from importlib import resources
from typing import Any, Final

from app.engine.network import Network
from app.osm import OSM_ATTRIBUTION

__all__ = [
    "MIT_TECH_SQUARE_ATTRIBUTION",
    "mit_tech_square_network",
    "mit_tech_square_network_data",
]

MIT_TECH_SQUARE_ATTRIBUTION: Final = OSM_ATTRIBUTION
_DATA_FILE: Final = "mit_tech_square.json"


def mit_tech_square_network_data() -> dict[str, list[dict[str, Any]]]:
    """The ``mit-tech-square`` network in the JSON shape of :meth:`Network.from_dict`.

    Returns
    -------
    dict
        ``{"nodes": [{"id", "x", "y"}, ...], "links": [{"id", "origin", "destination",
        "length", "kind"}, ...]}``, read from the package data on every call (a fresh copy
        the caller may change).

    Examples
    --------
    >>> data = mit_tech_square_network_data()
    >>> len(data["nodes"]), len(data["links"])
    (46, 97)
    >>> sorted({link["kind"] for link in data["links"]})
    ['path', 'street']
    """
    text = resources.files("app.scenarios").joinpath(_DATA_FILE).read_text(encoding="utf-8")
    data = json.loads(text)
    return {"nodes": data["nodes"], "links": data["links"]}


def mit_tech_square_network(*, route_links: int = 5) -> Network:
    """The ``mit-tech-square`` network as a :class:`Network`.

    Parameters
    ----------
    route_links : int, default 5
        Links per candidate exploration route.

    Returns
    -------
    Network
        With the default speeds (streets 11 m/s, paths 4 m/s, walking 1.5 m/s).

    Raises
    ------
    ValueError
        If `route_links` is not a positive integer.
    """
    return Network.from_dict(mit_tech_square_network_data(), route_links=route_links)
