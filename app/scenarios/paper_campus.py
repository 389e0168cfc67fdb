"""The ``paper-campus`` scenario: a synthetic stand-in for the paper's MIT campus network.

The paper (section Experiments, Simulation Setup, and the caption of figure route_assignments)
simulates 5 vehicles on a network of the MIT campus with 33 nodes and 106 directed links, made
of city streets (driven at 11 m/s) and shared pedestrian paths (driven at 4 m/s), with a
planning horizon of 5 minutes and exploration routes of 5 links.  That network came from
recorded pedestrian trajectories and is not published, so this module generates a campus of
the same size: a ring road with two cross streets around a network of interior paths.

Generator rule
--------------
Everything random comes from one ``numpy.random.Generator``; attempt ``k = 0, 1, ...`` uses
``numpy.random.default_rng(seed)`` for ``k = 0`` and ``numpy.random.default_rng([seed, k])``
afterwards, and the first attempt that passes every check below is returned (at most 64
attempts; every seed in ``0..9999`` passes at its first attempt, so retries are a safety net).
Within an attempt the draws are made in exactly this order:

1. Layout.  A grid of 7 columns ``c = 0..6`` by 5 rows ``r = 0..4`` (grid index
   ``g = 7 r + c``) with spacing ``dx = 800 / 6`` and ``dy = 500 / 4`` metres spans the
   ``800 m x 500 m`` campus.  The 20 grid points on the border are the ring road; the 15 others
   are interior.  Draw the column of the north-south cross street ``ns_col =
   rng.integers(2, 5)`` and the row of the east-west cross street ``ew_row = rng.integers(1,
   4)``.  Of the 8 interior points on neither cross street (in increasing ``g``) two are removed:
   ``rng.choice(those, size=2, replace=False)``.  The 33 remaining points are the nodes
   ``"n00".."n32"`` in increasing ``g`` (row by row from the south, west to east).
2. Jitter.  Draw ``J = rng.uniform(-1, 1, (35, 2))`` (one row per grid point, including the
   removed ones).  Point ``g`` starts at ``(c dx, r dy)``.  An interior point moves by
   ``(0.25 J[g, 0] dx, 0.25 J[g, 1] dy)``; a point on the south or north side (not a corner)
   moves along the side by ``0.2 J[g, 0] dx``; a point on the west or east side (not a corner)
   by ``0.2 J[g, 1] dy``; corners stay.  Then every border point moves outwards, away from the
   campus, by ``12 sin(pi s)`` metres, where ``s = x / 800`` on the south and north sides and
   ``s = y / 500`` on the west and east sides (the corners, where ``s`` is 0 or 1, stay), which
   bows every side slightly so that all 20 border points are corners of the convex hull and
   the ring road is part of any triangulation.  Coordinates are rounded to 0.01 m.
3. One-way streets.  Draw ``ns_dir = rng.integers(2)``, ``ring_start = rng.integers(20)`` and
   ``ring_dir = rng.integers(2)``.
4. Streets.  The ring road joins consecutive border points in counter-clockwise order starting
   at the south-west corner (20 segments, ring segment ``i`` joins border points ``i`` and
   ``i + 1 mod 20``); the east-west cross street joins ``(c, ew_row)`` to ``(c + 1, ew_row)``
   for ``c = 0..5`` (6 segments); the north-south cross street joins ``(ns_col, r)`` to
   ``(ns_col, r + 1)`` for ``r = 0..3`` (4 segments).  The whole north-south street is one-way,
   northbound (increasing ``r``) if ``ns_dir == 0`` and southbound otherwise; ring segments
   ``ring_start`` and ``ring_start + 1 (mod 20)`` are one-way, counter-clockwise if
   ``ring_dir == 0`` and clockwise otherwise.  Every other street segment is two-way.
5. Paths.  Triangulate the 33 nodes with :class:`scipy.spatial.Delaunay`.  The attempt fails
   if the triangulation drops a point or misses one of the 30 street segments.  Every other
   triangulation edge is a candidate shared path (two-way).  For the candidates, taken in
   increasing ``(i, j)`` order of their node indices ``i < j``, draw ``u =
   rng.uniform(0.75, 1.25, n_candidates)``; candidates joining two ring nodes (shortcuts
   across the ring road's corners) come first, then the rest, each group ordered by decreasing
   ``straight-line length * u`` (ties by candidate order).  Going through that order once,
   a candidate is dropped if afterwards every node still has at least two neighbours and the
   links (streets in their directions, kept paths both ways) are still strongly connected,
   until 26 candidates remain; the attempt fails if more remain after the pass.
6. Lengths.  The 56 kept segments, taken in increasing ``(i, j)`` order, get detour factors
   ``rng.uniform(1.0, 1.15, 56)``; a segment's links both have length ``round(straight-line
   distance * factor, 2)`` metres.
7. Links.  For each segment in that order, a two-way segment gives links ``i -> j`` then
   ``j -> i``, a one-way segment only its one direction; link ids are ``"{origin}->{dest}"``.
   The attempt fails unless the result has 33 nodes, 106 links, is strongly connected and no
   two links cross (a Delaunay sub-graph is planar, so this is a safety net).

Link split.  50 two-way segments and 6 one-way links: 24 two-way street segments (48 links),
6 one-way street links (the 4 of the north-south street and 2 on the ring road) and 26 two-way
paths (52 links), so 54 street links and 52 path links.

Examples
--------
>>> net = paper_campus_network()
>>> net.n_nodes, net.n_links
(33, 106)
>>> int(net.link_is_street.sum()), int((~net.link_is_street).sum())
(54, 52)
"""

from __future__ import annotations

import math
from typing import Any, Final

import numpy as np
import numpy.typing as npt
from scipy import sparse
from scipy.sparse import csgraph
from scipy.spatial import Delaunay

from app.engine._validation import integer
from app.engine.network import Network

__all__ = [
    "PAPER_CAMPUS_HORIZON_S",
    "PAPER_CAMPUS_ROUTE_LINKS",
    "PAPER_CAMPUS_VEHICLES",
    "paper_campus_network",
    "paper_campus_network_data",
]

PAPER_CAMPUS_VEHICLES: Final = 5
"""Fleet size of the paper's simulation."""
PAPER_CAMPUS_HORIZON_S: Final = 300.0
"""Planning horizon of the paper's simulation, in seconds (5 minutes)."""
PAPER_CAMPUS_ROUTE_LINKS: Final = 5
"""Links per exploration route in the paper's simulation."""

_N_NODES: Final = 33
_N_LINKS: Final = 106
_COLS: Final = 7
_ROWS: Final = 5
_WIDTH: Final = 800.0
_HEIGHT: Final = 500.0
_DX: Final = _WIDTH / (_COLS - 1)
_DY: Final = _HEIGHT / (_ROWS - 1)
_INTERIOR_JITTER: Final = 0.25
_SIDE_JITTER: Final = 0.2
_BOW_M: Final = 12.0
_PATH_PAIRS: Final = 26
_DETOUR: Final = (1.0, 1.15)
_PRUNE_NOISE: Final = (0.75, 1.25)
_MAX_ATTEMPTS: Final = 64

Edge = tuple[int, int]
FloatArray = npt.NDArray[np.float64]


def _border_cycle() -> list[int]:
    """Grid indices of the border points, counter-clockwise from the south-west corner."""
    south = list(range(_COLS))
    east = [r * _COLS + _COLS - 1 for r in range(1, _ROWS)]
    north = [(_ROWS - 1) * _COLS + c for c in range(_COLS - 2, -1, -1)]
    west = [r * _COLS for r in range(_ROWS - 2, 0, -1)]
    return south + east + north + west


def _layout(rng: np.random.Generator) -> tuple[FloatArray, list[int], int, int]:
    """Steps 1-2: node coordinates, kept grid indices, ``ns_col`` and ``ew_row``."""
    ns_col = int(rng.integers(2, 5))
    ew_row = int(rng.integers(1, 4))
    g = np.arange(_ROWS * _COLS)
    r, c = np.divmod(g, _COLS)
    interior = (c > 0) & (c < _COLS - 1) & (r > 0) & (r < _ROWS - 1)
    off_street = g[interior & (c != ns_col) & (r != ew_row)]
    removed = rng.choice(off_street, size=2, replace=False)

    jitter = rng.uniform(-1.0, 1.0, (g.size, 2))
    x = c * _DX
    y = r * _DY
    south_north = ((r == 0) | (r == _ROWS - 1)) & (c > 0) & (c < _COLS - 1)
    west_east = ((c == 0) | (c == _COLS - 1)) & (r > 0) & (r < _ROWS - 1)
    x = x + np.where(interior, _INTERIOR_JITTER, np.where(south_north, _SIDE_JITTER, 0.0)) * (
        jitter[:, 0] * _DX
    )
    y = y + np.where(interior, _INTERIOR_JITTER, np.where(west_east, _SIDE_JITTER, 0.0)) * (
        jitter[:, 1] * _DY
    )
    bow_x = _BOW_M * np.sin(np.pi * x / _WIDTH)
    bow_y = _BOW_M * np.sin(np.pi * y / _HEIGHT)
    y = np.where(south_north & (r == 0), y - bow_x, y)
    y = np.where(south_north & (r == _ROWS - 1), y + bow_x, y)
    x = np.where(west_east & (c == 0), x - bow_y, x)
    x = np.where(west_east & (c == _COLS - 1), x + bow_y, x)

    gone = set(removed.tolist())
    kept = [int(v) for v in g if int(v) not in gone]
    xy = np.round(np.stack([x, y], axis=1)[kept], 2)
    return xy, kept, ns_col, ew_row


def _streets(
    rng: np.random.Generator, node_of: dict[int, int], ns_col: int, ew_row: int
) -> tuple[list[Edge], dict[Edge, Edge]]:
    """Steps 3-4: street segments (as sorted node pairs) and the one-way ones' directions."""
    ns_dir = int(rng.integers(2))
    ring_start = int(rng.integers(20))
    ring_dir = int(rng.integers(2))
    border = [node_of[v] for v in _border_cycle()]
    ring = [(border[i], border[(i + 1) % len(border)]) for i in range(len(border))]
    ew = [(node_of[ew_row * _COLS + c], node_of[ew_row * _COLS + c + 1]) for c in range(6)]
    ns = [(node_of[r * _COLS + ns_col], node_of[(r + 1) * _COLS + ns_col]) for r in range(4)]

    one_way: dict[Edge, Edge] = {}
    for a, b in ns:
        one_way[(min(a, b), max(a, b))] = (a, b) if ns_dir == 0 else (b, a)
    for i in (ring_start, (ring_start + 1) % len(ring)):
        a, b = ring[i]
        one_way[(min(a, b), max(a, b))] = (a, b) if ring_dir == 0 else (b, a)
    segments = [(min(a, b), max(a, b)) for a, b in ring + ew + ns]
    return segments, one_way


def _arcs(segments: list[Edge], one_way: dict[Edge, Edge]) -> list[Edge]:
    """Directed links of segments: both directions, or the one direction of a one-way one."""
    arcs: list[Edge] = []
    for a, b in segments:
        arcs.extend([one_way[(a, b)]] if (a, b) in one_way else [(a, b), (b, a)])
    return arcs


def _strongly_connected(n: int, arcs: list[Edge]) -> bool:
    a, b = np.array(arcs, dtype=np.intp).reshape(-1, 2).T
    graph = sparse.coo_matrix((np.ones(a.size), (a, b)), shape=(n, n))
    n_comp, _ = csgraph.connected_components(graph, directed=True, connection="strong")
    return int(n_comp) == 1


def _crossings(xy: FloatArray, edges: list[Edge]) -> int:
    """Number of pairs of segments that cross properly (segments sharing a node excluded)."""
    e = np.array(edges, dtype=np.intp)
    p, q = xy[e[:, 0]], xy[e[:, 1]]
    i, j = np.triu_indices(len(edges), k=1)
    share = (e[i, :, None] == e[j, None, :]).any(axis=(1, 2))
    i, j = i[~share], j[~share]

    def orient(a: FloatArray, b: FloatArray, c: FloatArray) -> FloatArray:
        d: FloatArray = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (
            c[:, 0] - a[:, 0]
        )
        return d

    d1 = orient(p[i], q[i], p[j])
    d2 = orient(p[i], q[i], q[j])
    d3 = orient(p[j], q[j], p[i])
    d4 = orient(p[j], q[j], q[i])
    return int(np.count_nonzero((d1 * d2 < 0) & (d3 * d4 < 0)))


def _attempt(rng: np.random.Generator) -> dict[str, list[dict[str, Any]]] | None:
    """One draw of the generator rule; ``None`` if a check fails."""
    xy, kept, ns_col, ew_row = _layout(rng)
    n = len(kept)
    node_of = {g: i for i, g in enumerate(kept)}
    streets, one_way = _streets(rng, node_of, ns_col, ew_row)

    tri = Delaunay(xy)
    if np.asarray(tri.coplanar).size:
        return None
    delaunay: set[Edge] = set()
    for simplex in np.asarray(tri.simplices).tolist():
        for k in range(3):
            a, b = simplex[k], simplex[(k + 1) % 3]
            delaunay.add((min(a, b), max(a, b)))
    street_set = set(streets)
    if not street_set <= delaunay:
        return None

    candidates = sorted(delaunay - street_set)
    cand = np.array(candidates, dtype=np.intp)
    noise = rng.uniform(*_PRUNE_NOISE, len(candidates))
    straight = np.hypot(*(xy[cand[:, 0]] - xy[cand[:, 1]]).T)
    on_ring = set(node_of[v] for v in _border_cycle())
    chord = np.array([a in on_ring and b in on_ring for a, b in candidates])
    order = np.lexsort((-(straight * noise), ~chord))

    paths = set(candidates)
    degree = np.zeros(n, dtype=np.intp)
    for a, b in streets + candidates:
        degree[a] += 1
        degree[b] += 1
    street_arcs = _arcs(streets, one_way)
    for k in order.tolist():
        if len(paths) == _PATH_PAIRS:
            break
        a, b = candidates[k]
        if degree[a] <= 2 or degree[b] <= 2:
            continue
        if not _strongly_connected(n, street_arcs + _arcs(sorted(paths - {(a, b)}), {})):
            continue
        paths.discard((a, b))
        degree[a] -= 1
        degree[b] -= 1
    if len(paths) != _PATH_PAIRS:
        return None

    segments = sorted(street_set | paths)
    factor = rng.uniform(*_DETOUR, len(segments))
    ids = [f"n{i:02d}" for i in range(n)]
    links: list[dict[str, Any]] = []
    for (a, b), f in zip(segments, factor.tolist(), strict=True):
        length = round(math.hypot(*(xy[a] - xy[b]).tolist()) * f, 2)
        kind = "street" if (a, b) in street_set else "path"
        for o, d in _arcs([(a, b)], one_way):
            links.append(
                {
                    "id": Network.default_link_id(ids[o], ids[d]),
                    "origin": ids[o],
                    "destination": ids[d],
                    "length": length,
                    "kind": kind,
                }
            )

    arcs = [(int(link["origin"][1:]), int(link["destination"][1:])) for link in links]
    if n != _N_NODES or len(links) != _N_LINKS or not _strongly_connected(n, arcs):
        return None
    if _crossings(xy, segments):
        return None
    nodes = [
        {"id": node_id, "x": float(x), "y": float(y)}
        for node_id, (x, y) in zip(ids, xy.tolist(), strict=True)
    ]
    return {"nodes": nodes, "links": links}


def paper_campus_network_data(seed: int = 2017) -> dict[str, list[dict[str, Any]]]:
    """The ``paper-campus`` network in the JSON shape of :meth:`Network.from_dict`.

    Parameters
    ----------
    seed : int, default 2017
        Non-negative seed of the generator rule in the module notes; the same seed always
        gives the same network.

    Returns
    -------
    dict
        ``{"nodes": [{"id", "x", "y"}, ...], "links": [{"id", "origin", "destination",
        "length", "kind"}, ...]}`` with 33 nodes ``"n00".."n32"`` (coordinates in metres) and
        106 links (lengths in metres, kind ``"street"`` or ``"path"``), plain Python values.

    Raises
    ------
    ValueError
        If `seed` is not a non-negative integer.
    RuntimeError
        If no attempt of the generator rule succeeds (not known to happen).

    Examples
    --------
    >>> data = paper_campus_network_data()
    >>> len(data["nodes"]), len(data["links"])
    (33, 106)
    >>> data["nodes"][0]["id"], sorted({link["kind"] for link in data["links"]})
    ('n00', ['path', 'street'])
    >>> paper_campus_network_data(7) == paper_campus_network_data(7)
    True
    """
    seed = integer(seed, "seed")
    for attempt in range(_MAX_ATTEMPTS):
        rng = np.random.default_rng(seed if attempt == 0 else [seed, attempt])
        data = _attempt(rng)
        if data is not None:
            return data
    raise RuntimeError(f"paper-campus generator failed {_MAX_ATTEMPTS} attempts for seed={seed}")


def paper_campus_network(
    seed: int = 2017, *, route_links: int = PAPER_CAMPUS_ROUTE_LINKS
) -> Network:
    """The ``paper-campus`` network, built with the default :class:`~app.engine.network.Speeds`.

    Parameters
    ----------
    seed : int, default 2017
        Non-negative seed of the generator rule in the module notes.
    route_links : int, default 5
        Links per candidate exploration route, passed to :meth:`Network.from_dict`.

    Returns
    -------
    Network
        33 nodes, 106 directed links, strongly connected.

    Raises
    ------
    ValueError
        If `seed` is not a non-negative integer or `route_links` is not a positive integer.

    Examples
    --------
    >>> net = paper_campus_network()
    >>> net.n_nodes, net.n_links, net.routes.shape[1]
    (33, 106, 5)
    >>> paper_campus_network(route_links=3).routes.shape[1]
    3
    """
    data = paper_campus_network_data(seed)
    return Network.from_dict(data, route_links=route_links)
