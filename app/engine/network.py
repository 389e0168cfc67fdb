"""Street network of a shuttle fleet: nodes, directed links, travel times and exploration routes.

The network is the paper's directed graph ``G = (N, L)`` (section Preliminaries).  Every link
is a city street or a shared pedestrian path; vehicles drive streets at ``Speeds.street`` and
paths at ``Speeds.path``, and pedestrians walk every link at ``Speeds.pedestrian``.  Nodes and
links are addressed by their position in the input (node index, link index); their string ids
are kept for messages and for :meth:`Network.to_dict`.

Besides shortest travel times and fastest routes, the network precomputes the candidate routes
of the exploration planner (section Exploration to Reduce Uncertainty, Online Approach): for
every node, a set of walks of ``route_links`` links starting there.  The rule is documented on
:class:`Network`; what "route" means where, and the enumeration, in :mod:`app.engine._routes`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Final

import numpy as np
import numpy.typing as npt
from scipy import sparse
from scipy.sparse import csgraph

from app.engine._routes import candidate_routes
from app.engine._validation import index_array, integer, positive_float, real_number

__all__ = ["Network", "Speeds", "grid_network", "random_city_network"]

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class Speeds:
    """Travel speeds in m/s.

    Parameters
    ----------
    street : float, default 11.0
        Vehicle speed on city streets.
    path : float, default 4.0
        Vehicle speed on shared pedestrian paths.
    pedestrian : float, default 1.5
        Walking speed, on every link.

    Raises
    ------
    ValueError
        If a speed is not a finite number ``> 0``; the message names the field.

    Examples
    --------
    >>> Speeds().street
    11.0
    >>> Speeds(path=3.0).path
    3.0
    """

    street: float = 11.0
    path: float = 4.0
    pedestrian: float = 1.5

    def __post_init__(self) -> None:
        for name in ("street", "path", "pedestrian"):
            speed = positive_float(getattr(self, name), f"Speeds.{name}")
            object.__setattr__(self, name, speed)


_DEFAULT_SPEEDS: Final = Speeds()


def _readonly(array: npt.NDArray[Any]) -> npt.NDArray[Any]:
    array.setflags(write=False)
    return array


def _normalise_id(value: object, where: str) -> str:
    if isinstance(value, bool) or not isinstance(value, (str, int, np.integer)):
        raise ValueError(f"{where}: id must be a str or int, got {value!r}")
    return str(value)


def _positions(ids: Sequence[str], kind: str) -> dict[str, int]:
    """Position of each of the `kind` ids; a repeated id is an error naming it and its place."""
    position: dict[str, int] = {}
    for i, key in enumerate(ids):
        if key in position:
            raise ValueError(f"{kind}s: duplicate {kind} id {key!r} ({kind}s[{i}])")
        position[key] = i
    return position


def _field(item: object, key: str, where: str) -> object:
    if not isinstance(item, Mapping):
        raise ValueError(f"{where} must be a mapping, got {type(item).__name__}")
    if key not in item:
        raise ValueError(f"{where} is missing {key!r}")
    return item[key]


class Network:
    """Directed street network with travel times and candidate exploration routes.

    Usually built with :meth:`from_dict`.  Immutable: every array attribute is read-only, and
    lazily computed matrices are cached.

    Parameters
    ----------
    node_ids : sequence of str or int
        Node ids, normalised to ``str``; node ``i`` of every array is ``node_ids[i]``.
    xy : array_like, shape (N, 2)
        Node coordinates in metres.
    link_origin, link_destination : array_like of int, shape (L,)
        Origin and destination node index of each link.
    link_length : array_like, shape (L,)
        Link lengths in metres, finite and ``> 0``.
    link_is_street : array_like of bool, shape (L,)
        True for city streets, False for shared pedestrian paths.
    link_ids : sequence of str, optional
        Link ids; by default ``f"{origin_id}->{destination_id}"``.
    speeds : Speeds, optional
        Vehicle and pedestrian speeds.
    route_links : int, default 5
        Number of links ``T`` of every candidate exploration route.
    max_routes_per_node : int, default 256
        Most candidate routes kept per start node.

    Raises
    ------
    ValueError
        If the network is empty or not strongly connected, a node id is duplicated, a
        coordinate is not finite, a link references an unknown node, is a self-loop, has a
        non-positive or non-finite length, or duplicates another link (same id, or same origin
        and destination), or if `route_links` or `max_routes_per_node` is not a positive
        integer.  The message names the offending node, link or argument.

    Notes
    -----
    Candidate routes.  From every node, the candidates are all non-backtracking walks of
    exactly ``T = route_links`` links: after taking link ``u -> v`` a walk never takes
    ``v -> u`` next, unless ``v -> u`` is the only link out of ``v`` (a dead end, where the walk
    must turn).  Walks are enumerated depth first, the outgoing links of every node tried in
    link-index order, which makes the order lexicographic in the links' indices.  If a node has
    ``M > K = max_routes_per_node`` walks, those at positions ``floor(j M / K)``,
    ``j = 0..K-1``, of that order are kept.  A candidate route may revisit nodes and links.  In a
    strongly connected network every node has at least one candidate route.

    A candidate route is identified by its route index, its row in :attr:`routes`; the routes
    starting at node ``n`` are ``routes[route_offsets[n]:route_offsets[n + 1]]``.  The fastest
    route of :meth:`route` is another thing: a minimum-travel-time path of any length.

    Examples
    --------
    >>> net = Network.from_dict(
    ...     {
    ...         "nodes": [{"id": "a", "x": 0, "y": 0}, {"id": "b", "x": 110, "y": 0}],
    ...         "links": [
    ...             {"origin": "a", "destination": "b", "length": 110, "kind": "street"},
    ...             {"origin": "b", "destination": "a", "length": 110, "kind": "path"},
    ...         ],
    ...     },
    ...     route_links=3,
    ... )
    >>> net.link_ids
    ('a->b', 'b->a')
    >>> net.link_time.tolist()
    [10.0, 27.5]
    >>> net.travel_time.tolist()
    [[0.0, 10.0], [27.5, 0.0]]
    >>> net.routes.tolist()
    [[0, 1, 0], [1, 0, 1]]
    """

    _node_ids: tuple[str, ...]
    _node_index: dict[str, int]
    _xy: FloatArray
    _link_ids: tuple[str, ...]
    _link_index: dict[str, int]
    _origin: IndexArray
    _destination: IndexArray
    _length: FloatArray
    _is_street: BoolArray
    _time: FloatArray
    _walk: FloatArray
    _reverse: IndexArray
    _out_idx: IndexArray
    _out_ptr: IndexArray
    _in_idx: IndexArray
    _in_ptr: IndexArray
    _adjacency: sparse.csr_matrix
    _speeds: Speeds
    _route_links: int
    _max_routes_per_node: int

    def __init__(
        self,
        node_ids: Sequence[str | int],
        xy: npt.ArrayLike,
        link_origin: npt.ArrayLike,
        link_destination: npt.ArrayLike,
        link_length: npt.ArrayLike,
        link_is_street: npt.ArrayLike,
        *,
        link_ids: Sequence[str] | None = None,
        speeds: Speeds = _DEFAULT_SPEEDS,
        route_links: int = 5,
        max_routes_per_node: int = 256,
    ) -> None:
        if not isinstance(speeds, Speeds):
            raise ValueError(f"speeds must be a Speeds, got {type(speeds).__name__}")
        route_links = integer(route_links, "route_links", low=1)
        max_routes_per_node = integer(max_routes_per_node, "max_routes_per_node", low=1)

        ids = tuple(_normalise_id(v, f"node_ids[{i}]") for i, v in enumerate(node_ids))
        if not ids:
            raise ValueError("nodes: the network has no nodes")
        index = _positions(ids, "node")
        n = len(ids)

        coords = np.array(xy, dtype=np.float64)
        if coords.shape != (n, 2):
            raise ValueError(f"xy must have shape ({n}, 2), got {coords.shape}")
        bad_xy = np.nonzero(~np.isfinite(coords).all(axis=1))[0]
        if bad_xy.size:
            i = int(bad_xy[0])
            raise ValueError(
                f"node {ids[i]!r} has non-finite coordinates ({coords[i, 0]}, {coords[i, 1]})"
            )

        origin = index_array(link_origin, "link_origin", high=n)
        dest = index_array(link_destination, "link_destination", high=n)
        length = np.array(link_length, dtype=np.float64)
        street = np.asarray(link_is_street)
        n_links = origin.size
        for name, arr in (
            ("link_destination", dest),
            ("link_length", length),
            ("link_is_street", street),
        ):
            if arr.shape != (n_links,):
                raise ValueError(f"{name} must have shape ({n_links},), got {arr.shape}")
        if street.dtype != np.bool_:
            raise ValueError(f"link_is_street must be boolean, got dtype {street.dtype}")
        if link_ids is None:
            lids = tuple(
                Network.default_link_id(ids[o], ids[d]) for o, d in zip(origin, dest, strict=True)
            )
        else:
            lids = tuple(link_ids)
            if len(lids) != n_links:
                raise ValueError(f"link_ids must have {n_links} entries, got {len(lids)}")
            for i, lid in enumerate(lids):
                if not isinstance(lid, str):
                    raise ValueError(f"link_ids[{i}] must be a str, got {lid!r}")
        if n_links == 0:
            raise ValueError("links: the network has no links")

        loops = np.nonzero(origin == dest)[0]
        if loops.size:
            i = int(loops[0])
            raise ValueError(f"link {lids[i]!r} is a self-loop at node {ids[origin[i]]!r}")
        bad_len = np.nonzero(~(np.isfinite(length) & (length > 0)))[0]
        if bad_len.size:
            i = int(bad_len[0])
            raise ValueError(f"link {lids[i]!r} must have a finite length > 0, got {length[i]}")
        link_index = _positions(lids, "link")
        key = origin.astype(np.int64) * n + dest
        key_order = np.argsort(key, kind="stable")
        sorted_key = key[key_order]
        dup = np.nonzero(sorted_key[1:] == sorted_key[:-1])[0]
        if dup.size:
            first, second = int(key_order[dup[0]]), int(key_order[dup[0] + 1])
            raise ValueError(
                f"links {lids[first]!r} and {lids[second]!r} both go from node "
                f"{ids[origin[first]]!r} to node {ids[dest[first]]!r}"
            )

        time = np.where(street, length / speeds.street, length / speeds.path)
        adjacency = sparse.csr_matrix((time, (origin, dest)), shape=(n, n))
        _check_strongly_connected(adjacency, ids)

        out_order = np.argsort(origin, kind="stable").astype(np.intp)
        in_order = np.argsort(dest, kind="stable").astype(np.intp)
        rev_key = dest.astype(np.int64) * n + origin
        pos = np.minimum(np.searchsorted(sorted_key, rev_key), n_links - 1)
        reverse = np.where(sorted_key[pos] == rev_key, key_order[pos], -1).astype(np.intp)

        s = object.__setattr__
        s(self, "_node_ids", ids)
        s(self, "_node_index", index)
        s(self, "_xy", _readonly(coords))
        s(self, "_link_ids", lids)
        s(self, "_link_index", link_index)
        s(self, "_origin", _readonly(origin))
        s(self, "_destination", _readonly(dest))
        s(self, "_length", _readonly(length))
        s(self, "_is_street", _readonly(street.copy()))
        s(self, "_time", _readonly(time))
        s(self, "_walk", _readonly(length / speeds.pedestrian))
        s(self, "_reverse", _readonly(reverse))
        s(self, "_out_idx", _readonly(out_order))
        s(self, "_out_ptr", _readonly(_pointer(origin, n)))
        s(self, "_in_idx", _readonly(in_order))
        s(self, "_in_ptr", _readonly(_pointer(dest, n)))
        s(self, "_adjacency", adjacency)
        s(self, "_speeds", speeds)
        s(self, "_route_links", route_links)
        s(self, "_max_routes_per_node", max_routes_per_node)

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError(f"Network is immutable; cannot set {name!r}")

    def __delattr__(self, name: str) -> None:
        raise AttributeError(f"Network is immutable; cannot delete {name!r}")

    def __repr__(self) -> str:
        return f"Network(n_nodes={self.n_nodes}, n_links={self.n_links})"

    @staticmethod
    def default_link_id(origin: str, destination: str) -> str:
        """The id a link from node `origin` to `destination` gets when it is given none.

        >>> Network.default_link_id("a", "b")
        'a->b'
        """
        return f"{origin}->{destination}"

    # Construction from / to the JSON shape.

    @classmethod
    def from_dict(
        cls,
        data: Mapping[str, Any],
        *,
        speeds: Speeds = _DEFAULT_SPEEDS,
        route_links: int = 5,
        max_routes_per_node: int = 256,
    ) -> Network:
        """Build a network from its JSON shape.

        This only parses: it reads the fields, turns ids into node indices and numbers into
        floats, and hands the arrays to :class:`Network`, whose checks (finite coordinates,
        positive lengths, no self-loops or repeated links, strong connectivity...) it does
        not repeat.

        Parameters
        ----------
        data : mapping
            ``{"nodes": [{"id", "x", "y"}, ...], "links": [{"id" (optional), "origin",
            "destination", "length", "kind"}, ...]}``.  Node ids are str or int (normalised to
            str); ``origin``/``destination`` are node ids; ``length`` is in metres; ``kind``
            is ``"street"`` or ``"path"``.
        speeds : Speeds, optional
            Vehicle and pedestrian speeds.
        route_links : int, default 5
            Links per candidate exploration route.
        max_routes_per_node : int, default 256
            Most candidate routes kept per start node.

        Returns
        -------
        Network

        Raises
        ------
        ValueError
            If `data` is malformed (a missing field; an id that is not a str or int, or a link
            id that is not a str; a coordinate or length that is not a real number; a repeated
            node id or a reference to an unknown node; an unknown kind) or fails a check of
            :class:`Network`; the message names the item.

        Examples
        --------
        >>> data = {
        ...     "nodes": [{"id": 1, "x": 0.0, "y": 0.0}, {"id": 2, "x": 0.0, "y": 40.0}],
        ...     "links": [
        ...         {"id": "up", "origin": 1, "destination": 2, "length": 40.0, "kind": "path"},
        ...         {"id": "down", "origin": 2, "destination": 1, "length": 40.0, "kind": "path"},
        ...     ],
        ... }
        >>> net = Network.from_dict(data)
        >>> net.node_ids, net.link_index("down")
        (('1', '2'), 1)
        """
        nodes = _field(data, "nodes", "data")
        links = _field(data, "links", "data")
        if not isinstance(nodes, Sequence) or isinstance(nodes, str):
            raise ValueError("data['nodes'] must be a list")
        if not isinstance(links, Sequence) or isinstance(links, str):
            raise ValueError("data['links'] must be a list")

        ids: list[str] = []
        xy: list[tuple[float, float]] = []
        for i, node in enumerate(nodes):
            where = f"nodes[{i}]"
            ids.append(_normalise_id(_field(node, "id", where), where))
            xy.append(
                (
                    real_number(_field(node, "x", where), f"{where}['x']"),
                    real_number(_field(node, "y", where), f"{where}['y']"),
                )
            )
        position = _positions(ids, "node")

        origin: list[int] = []
        dest: list[int] = []
        length: list[float] = []
        street: list[bool] = []
        lids: list[str] = []
        for i, link in enumerate(links):
            where = f"links[{i}]"
            o = _normalise_id(_field(link, "origin", where), f"{where}['origin']")
            d = _normalise_id(_field(link, "destination", where), f"{where}['destination']")
            raw_id = link.get("id") if isinstance(link, Mapping) else None
            if raw_id is not None and not isinstance(raw_id, str):
                raise ValueError(f"{where}['id'] must be a str, got {raw_id!r}")
            lid = raw_id if raw_id is not None else cls.default_link_id(o, d)
            for role, node_id in (("origin", o), ("destination", d)):
                if node_id not in position:
                    raise ValueError(f"link {lid!r} ({where}): unknown {role} node {node_id!r}")
            kind = _field(link, "kind", where)
            if kind not in ("street", "path"):
                raise ValueError(
                    f"link {lid!r} ({where}): unknown kind {kind!r}, expected 'street' or 'path'"
                )
            origin.append(position[o])
            dest.append(position[d])
            length.append(real_number(_field(link, "length", where), f"link {lid!r} length"))
            street.append(kind == "street")
            lids.append(lid)
        return cls(
            ids,
            xy,
            origin,
            dest,
            length,
            np.array(street, dtype=np.bool_),  # boolean even when there are no links
            link_ids=lids,
            speeds=speeds,
            route_links=route_links,
            max_routes_per_node=max_routes_per_node,
        )

    def to_dict(self) -> dict[str, list[dict[str, Any]]]:
        """The network in its JSON shape; ``Network.from_dict(net.to_dict())`` rebuilds it.

        Speeds and route settings are not part of the shape.

        Returns
        -------
        dict
            ``{"nodes": [...], "links": [...]}`` with plain Python values.

        Examples
        --------
        >>> net = grid_network(1, 2)
        >>> link = net.to_dict()["links"][1]
        >>> link["id"], link["origin"], link["length"], link["kind"]
        ('r0c1->r0c0', 'r0c1', 100.0, 'street')
        >>> Network.from_dict(net.to_dict()).to_dict() == net.to_dict()
        True
        """
        ids = self._node_ids
        nodes = [
            {"id": node_id, "x": float(x), "y": float(y)}
            for node_id, (x, y) in zip(ids, self._xy.tolist(), strict=True)
        ]
        links = [
            {
                "id": lid,
                "origin": ids[o],
                "destination": ids[d],
                "length": float(length),
                "kind": "street" if street else "path",
            }
            for lid, o, d, length, street in zip(
                self._link_ids,
                self._origin.tolist(),
                self._destination.tolist(),
                self._length.tolist(),
                self._is_street.tolist(),
                strict=True,
            )
        ]
        return {"nodes": nodes, "links": links}

    # Nodes and links.

    @property
    def node_ids(self) -> tuple[str, ...]:
        """Node ids, in node-index order."""
        return self._node_ids

    @property
    def n_nodes(self) -> int:
        """Number of nodes ``N``."""
        return len(self._node_ids)

    @property
    def n_links(self) -> int:
        """Number of links ``L``."""
        return len(self._link_ids)

    @property
    def xy(self) -> FloatArray:
        """Node coordinates in metres, shape (N, 2)."""
        return self._xy

    @property
    def link_ids(self) -> tuple[str, ...]:
        """Link ids, in link-index order."""
        return self._link_ids

    @property
    def link_origin(self) -> IndexArray:
        """Origin node index of each link, shape (L,)."""
        return self._origin

    @property
    def link_destination(self) -> IndexArray:
        """Destination node index of each link, shape (L,)."""
        return self._destination

    @property
    def link_length(self) -> FloatArray:
        """Link lengths in metres, shape (L,)."""
        return self._length

    @property
    def link_is_street(self) -> BoolArray:
        """True for streets, False for shared paths, shape (L,)."""
        return self._is_street

    @property
    def link_time(self) -> FloatArray:
        """Vehicle traversal time of each link in seconds, shape (L,)."""
        return self._time

    @property
    def link_walk_time(self) -> FloatArray:
        """Pedestrian traversal time of each link in seconds, shape (L,)."""
        return self._walk

    @property
    def link_reverse(self) -> IndexArray:
        """Index of the link going the opposite way of each link, or -1, shape (L,)."""
        return self._reverse

    @property
    def speeds(self) -> Speeds:
        """Speeds used for the travel times."""
        return self._speeds

    @property
    def route_links(self) -> int:
        """Number of links ``T`` of every candidate route."""
        return self._route_links

    @property
    def max_routes_per_node(self) -> int:
        """Most candidate routes kept per start node."""
        return self._max_routes_per_node

    def node_index(self, node_id: str | int) -> int:
        """Index of a node.

        Parameters
        ----------
        node_id : str or int
            Node id (an int is looked up as its ``str``).

        Returns
        -------
        int

        Raises
        ------
        ValueError
            If there is no node `node_id`.

        Examples
        --------
        >>> grid_network(2, 2).node_index("r1c0")
        2
        """
        key = _normalise_id(node_id, "node_id")
        try:
            return self._node_index[key]
        except KeyError:
            raise ValueError(f"node_id: unknown node {key!r}") from None

    def link_index(self, link_id: str) -> int:
        """Index of a link.

        Parameters
        ----------
        link_id : str
            Link id.

        Returns
        -------
        int

        Raises
        ------
        ValueError
            If there is no link `link_id`.

        Examples
        --------
        >>> grid_network(1, 2).link_index("r0c1->r0c0")
        1
        """
        try:
            return self._link_index[link_id]
        except (KeyError, TypeError):
            raise ValueError(f"link_id: unknown link {link_id!r}") from None

    def out_links(self, node: int) -> IndexArray:
        """Links leaving a node, in link-index order.

        Parameters
        ----------
        node : int
            Node index.

        Returns
        -------
        ndarray of intp
            Read-only link indices.

        Raises
        ------
        ValueError
            If `node` is not a node index.

        Examples
        --------
        >>> grid_network(2, 2).out_links(0).tolist()
        [0, 4]
        """
        i = self._check_node(node, "node")
        return self._out_idx[self._out_ptr[i] : self._out_ptr[i + 1]]

    def in_links(self, node: int) -> IndexArray:
        """Links entering a node, in link-index order.

        Parameters
        ----------
        node : int
            Node index.

        Returns
        -------
        ndarray of intp
            Read-only link indices.

        Raises
        ------
        ValueError
            If `node` is not a node index.

        Examples
        --------
        >>> grid_network(2, 2).in_links(0).tolist()
        [1, 5]
        """
        i = self._check_node(node, "node")
        return self._in_idx[self._in_ptr[i] : self._in_ptr[i + 1]]

    # Travel times, fastest routes and candidate routes.

    @cached_property
    def travel_time(self) -> FloatArray:
        """Minimum vehicle travel time in seconds from row node to column node, shape (N, N).

        Examples
        --------
        >>> grid_network(1, 3).travel_time[0].round(3).tolist()
        [0.0, 9.091, 18.182]
        """
        times = np.asarray(csgraph.dijkstra(self._adjacency, directed=True), dtype=np.float64)
        return _readonly(times)

    @cached_property
    def walk_time(self) -> FloatArray:
        """Minimum walking time in seconds along the (directed) links, shape (N, N).

        Examples
        --------
        >>> grid_network(1, 2).walk_time.round(2).tolist()
        [[0.0, 66.67], [66.67, 0.0]]
        """
        adjacency = sparse.csr_matrix(
            (self._walk, (self._origin, self._destination)), shape=(self.n_nodes,) * 2
        )
        times = np.asarray(csgraph.dijkstra(adjacency, directed=True), dtype=np.float64)
        return _readonly(times)

    def route(self, origin: int, destination: int) -> IndexArray:
        """Links of the fastest route between two nodes (a minimum-travel-time path).

        Not a candidate route: it has any number of links and no route index.  Among equally
        fast paths the one chosen is fixed: walking back from `destination`, each step takes
        the lowest-index link that lies on a fastest path.

        Parameters
        ----------
        origin, destination : int
            Node indices.

        Returns
        -------
        ndarray of intp
            Link indices from `origin` to `destination` (empty if they are equal).

        Raises
        ------
        ValueError
            If `origin` or `destination` is not a node index.

        Examples
        --------
        >>> net = grid_network(2, 2)
        >>> [net.link_ids[i] for i in net.route(0, 3)]
        ['r0c0->r1c0', 'r1c0->r1c1']
        """
        o = self._check_node(origin, "origin")
        v = self._check_node(destination, "destination")
        dist = self.travel_time[o]
        links: list[int] = []
        while v != o:
            cand = self._in_idx[self._in_ptr[v] : self._in_ptr[v + 1]]
            before = dist[self._origin[cand]]
            tol = 1e-9 * max(float(dist[v]), 1.0)
            on_fastest = (before + self._time[cand] <= dist[v] + tol) & (before < dist[v])
            link = int(cand[int(np.argmax(on_fastest))])
            links.append(link)
            v = int(self._origin[link])
        return np.array(links[::-1], dtype=np.intp)

    @cached_property
    def _candidates(self) -> tuple[IndexArray, IndexArray]:
        routes, offsets = candidate_routes(
            self._out_ptr,
            self._out_idx,
            self._destination,
            self._reverse,
            self._route_links,
            self._max_routes_per_node,
        )
        return _readonly(routes), _readonly(offsets)

    @property
    def routes(self) -> IndexArray:
        """Candidate exploration routes as link indices, shape (R, route_links).

        Row ``r`` is the candidate route of route index ``r``.  Built on first access, by the
        rule in the :class:`Network` notes.

        Raises
        ------
        ValueError
            If `route_links` is so large that the walks per node cannot be counted in 64 bits.

        Examples
        --------
        >>> grid_network(1, 2, route_links=2).routes.tolist()
        [[0, 1], [1, 0]]
        """
        return self._candidates[0]

    @property
    def route_offsets(self) -> IndexArray:
        """Offsets of the candidate routes starting at each node, shape (N + 1,).

        The routes starting at node ``n`` are ``routes[route_offsets[n]:route_offsets[n + 1]]``.

        Examples
        --------
        >>> grid_network(1, 2, route_links=2).route_offsets.tolist()
        [0, 1, 2]
        """
        return self._candidates[1]

    def _check_node(self, node: object, name: str) -> int:
        i = integer(node, name)
        if i >= self.n_nodes:
            raise ValueError(f"{name} = {i} is not a node index in [0, {self.n_nodes})")
        return i


def _pointer(owner: IndexArray, n: int) -> IndexArray:
    return np.concatenate([[0], np.cumsum(np.bincount(owner, minlength=n))]).astype(np.intp)


def _reached_from_first(adjacency: sparse.csr_matrix) -> BoolArray:
    reached = np.zeros(adjacency.shape[0], dtype=bool)
    order = csgraph.breadth_first_order(adjacency, 0, directed=True, return_predecessors=False)
    reached[order] = True
    return reached


def _check_strongly_connected(adjacency: sparse.csr_matrix, ids: tuple[str, ...]) -> None:
    n_comp, _ = csgraph.connected_components(adjacency, directed=True, connection="strong")
    if n_comp == 1:
        return
    reached = _reached_from_first(adjacency)
    if not reached.all():
        v = int(np.argmin(reached))
        raise ValueError(
            f"network is not strongly connected: node {ids[0]!r} cannot reach node {ids[v]!r}"
        )
    v = int(np.argmin(_reached_from_first(adjacency.T.tocsr())))
    raise ValueError(
        f"network is not strongly connected: node {ids[v]!r} cannot reach node {ids[0]!r}"
    )


def grid_network(
    rows: int,
    cols: int,
    *,
    spacing: float = 100.0,
    path_every: int = 0,
    rng: np.random.Generator | None = None,
    speeds: Speeds = _DEFAULT_SPEEDS,
    route_links: int = 5,
    max_routes_per_node: int = 256,
) -> Network:
    """A rectangular grid of two-way links, for tests and benchmarks.

    Node ``r{r}c{c}`` sits at ``(c * spacing, r * spacing)`` and has index ``r * cols + c``.
    Neighbouring nodes are joined by a pair of opposite links (the forward one, towards the
    higher index, first); pairs are numbered ``k = 0, 1, ...`` horizontal ones row by row, then
    vertical ones, and pair ``k`` gets links ``2k`` and ``2k + 1``.

    Parameters
    ----------
    rows, cols : int
        Grid size, ``>= 1`` each, at least 2 nodes.
    spacing : float, default 100.0
        Distance between neighbouring nodes in metres, finite and ``> 0``.
    path_every : int, default 0
        If ``> 0``, pair ``k`` is a shared path when ``(k + 1) % path_every == 0``; otherwise
        every link is a street.
    rng : numpy.random.Generator, optional
        If given, each pair's length is ``spacing`` times a draw from U(1, 1.5), which makes
        fastest routes unique almost surely.
    speeds, route_links, max_routes_per_node
        Passed to :class:`Network`.

    Returns
    -------
    Network

    Raises
    ------
    ValueError
        If `rows`, `cols`, `spacing` or `path_every` is out of range.

    Examples
    --------
    >>> net = grid_network(2, 3, path_every=2)
    >>> net.n_nodes, net.n_links, int(net.link_is_street.sum())
    (6, 14, 8)
    """
    rows = integer(rows, "rows", low=1)
    cols = integer(cols, "cols", low=1)
    if rows * cols < 2:
        raise ValueError(f"rows * cols must be >= 2, got {rows} * {cols}")
    spacing = positive_float(spacing, "spacing")
    integer(path_every, "path_every")
    if rng is not None and not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")

    grid = np.arange(rows * cols).reshape(rows, cols)
    a = np.concatenate([grid[:, :-1].ravel(), grid[:-1, :].ravel()])
    b = np.concatenate([grid[:, 1:].ravel(), grid[1:, :].ravel()])
    pairs = a.size
    length = np.full(pairs, spacing)
    if rng is not None:
        length *= rng.uniform(1.0, 1.5, pairs)
    street = np.ones(pairs, dtype=bool)
    if path_every > 0:
        street[(np.arange(pairs) + 1) % path_every == 0] = False
    rr, cc = np.divmod(np.arange(rows * cols), cols)
    return Network(
        [f"r{r}c{c}" for r, c in zip(rr.tolist(), cc.tolist(), strict=True)],
        np.stack([cc * spacing, rr * spacing], axis=1),
        np.stack([a, b], axis=1).ravel(),
        np.stack([b, a], axis=1).ravel(),
        np.repeat(length, 2),
        np.repeat(street, 2),
        speeds=speeds,
        route_links=route_links,
        max_routes_per_node=max_routes_per_node,
    )


def random_city_network(
    n_nodes: int,
    *,
    rng: np.random.Generator,
    spacing: float = 100.0,
    jitter: float = 0.3,
    path_fraction: float = 0.15,
    speeds: Speeds = _DEFAULT_SPEEDS,
    route_links: int = 5,
    max_routes_per_node: int = 256,
) -> Network:
    """A random, strongly connected, planar city-like network with about ``3 n_nodes`` links.

    Nodes ``n0, n1, ...`` fill a near-square grid row by row (the last row may be partial),
    each moved by up to ``jitter * spacing`` in x and y.  The grid's neighbour pairs on a
    random spanning tree become two-way streets, which makes the network strongly connected;
    every other pair becomes a two-way street with probability 0.45, a one-way street in a
    random direction with probability 0.2, and is left out otherwise.  A pair is a shared path
    (both directions) with probability `path_fraction`.  A link's length is the straight-line
    distance between its nodes times a draw from U(1, 1.2).

    Parameters
    ----------
    n_nodes : int
        Number of nodes, ``>= 2``.
    rng : numpy.random.Generator
        The only source of randomness.
    spacing : float, default 100.0
        Grid spacing in metres, finite and ``> 0``.
    jitter : float, default 0.3
        Largest node displacement as a fraction of `spacing`, in ``[0, 0.5)``.
    path_fraction : float, default 0.15
        Probability that a pair of nodes is joined by shared paths, in ``[0, 1]``.
    speeds, route_links, max_routes_per_node
        Passed to :class:`Network`.

    Returns
    -------
    Network

    Raises
    ------
    ValueError
        If an argument is out of range; the message names it.

    Examples
    --------
    >>> import numpy as np
    >>> net = random_city_network(400, rng=np.random.default_rng(1))
    >>> net.n_nodes, 2.5 < net.n_links / net.n_nodes < 3.5
    (400, True)
    """
    n = integer(n_nodes, "n_nodes", low=2)
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    spacing = positive_float(spacing, "spacing")
    jitter = real_number(jitter, "jitter")
    if not 0 <= jitter < 0.5:
        raise ValueError(f"jitter must be in [0, 0.5), got {jitter}")
    path_fraction = real_number(path_fraction, "path_fraction")
    if not 0 <= path_fraction <= 1:
        raise ValueError(f"path_fraction must be in [0, 1], got {path_fraction}")

    cols = math.ceil(math.sqrt(n))
    node = np.arange(n)
    row, col = np.divmod(node, cols)
    xy = np.stack([col, row], axis=1) * spacing
    xy = xy + rng.uniform(-jitter, jitter, (n, 2)) * spacing

    right = node[(col + 1 < cols) & (node + 1 < n)]
    down = node[node + cols < n]
    a = np.concatenate([right, down])
    b = np.concatenate([right + 1, down + cols])
    pairs = a.size
    weight = sparse.csr_matrix((rng.uniform(1.0, 2.0, pairs), (a, b)), shape=(n, n))
    tree = csgraph.minimum_spanning_tree(weight).tocoo()
    tree_key = np.minimum(tree.row, tree.col).astype(np.int64) * n + np.maximum(tree.row, tree.col)
    in_tree = np.isin(a.astype(np.int64) * n + b, tree_key)

    draw = rng.random(pairs)
    forward = in_tree | (draw < 0.55)
    backward = in_tree | (draw < 0.45) | ((draw >= 0.55) & (draw < 0.65))
    street = rng.random(pairs) >= path_fraction
    factor = rng.uniform(1.0, 1.2, (pairs, 2))
    straight = np.hypot(*(xy[a] - xy[b]).T)

    keep = np.stack([forward, backward], axis=1).ravel()
    origin = np.stack([a, b], axis=1).ravel()[keep]
    dest = np.stack([b, a], axis=1).ravel()[keep]
    length = (straight[:, None] * factor).ravel()[keep]
    kind = np.repeat(street, 2)[keep]
    return Network(
        [f"n{i}" for i in range(n)],
        xy,
        origin,
        dest,
        length,
        kind,
        speeds=speeds,
        route_links=route_links,
        max_routes_per_node=max_routes_per_node,
    )
