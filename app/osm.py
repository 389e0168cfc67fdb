"""OpenStreetMap import: an OSM XML extract to a network in the JSON shape of ``Network``.

:func:`read_osm` (or :func:`parse_osm` on text already in memory) reads the nodes and ways of an
OSM XML file with a streaming ``xml.etree.ElementTree.iterparse`` (relations are ignored);
:func:`osm_network_data` turns them into ``{"nodes": [...], "links": [...]}`` for
:meth:`app.engine.Network.from_dict`.  The steps, in order:

1. Kind.  A way is used if :func:`highway_kind` gives it a kind: ``"street"`` for the drivable
   classes in :data:`STREET_HIGHWAYS`, ``"path"`` for the shared pedestrian ways in
   :data:`PATH_HIGHWAYS`.  Everything else is dropped: ``motorway`` and ``motorway_link`` (no
   pedestrians), ``steps`` (no vehicle), ``bridleway``, ``busway``, ``corridor``,
   ``construction``, ``proposed``, ``platform`` and any other value; ways tagged ``area=yes``
   (a plaza's outline is not a way to walk along), ``access=no|private``, and service roads
   tagged ``service=parking|parking_aisle|driveway|emergency_access|drive-through`` (the same
   service roads osmnx leaves out of its drive network).
2. Direction.  Paths are two-way.  On streets ``oneway=yes|true|1`` is one-way along the way,
   ``oneway=-1|reverse`` against it, ``oneway=reversible`` drops the way (it has no fixed
   direction), and any other value (``no``, ``alternating``...) is two-way; without a
   ``oneway`` tag, ``junction=roundabout|circular`` is one-way along the way.
3. Clipping.  A way node is kept if the file defines it and it lies inside the bounding box
   (bounds included): the ``bbox`` argument, else the file's ``<bounds>``, else no clipping.
   Only the segments between two consecutive kept nodes of a way are used, so a way leaving
   the box or referencing a node missing from the file is cut there.  Segments repeated
   between the same two nodes with the same kind are merged (two opposite one-way segments
   make a two-way one).
4. Largest strongly connected component of the directed segment graph (most nodes; ties by
   most directed segments, then by the smallest node id); the rest is dropped.
5. Simplification to junctions.  A node is kept if it is not joined to exactly two other nodes
   by exactly two segments, or if its two segments differ in kind or direction (two-way and
   one-way, or two one-way segments that do not flow through it); every chain of segments
   between kept nodes becomes one link whose length is the chain's polyline length.
6. Parallel links.  The engine rejects two links with the same origin and destination, and
   self-loops.  Chains are placed in the order: single segments first, streets before paths,
   shorter first (then by node ids).  A chain that would repeat an already placed origin and
   destination, or would start and end at one node, is split at its inner node closest to
   half its length (that node is kept), and the two halves are placed in turn; a single
   segment cannot be split, so only its directions that are not yet taken are kept (a street
   wins over a path between the same two nodes, and the same two nodes give the same
   length).  Splitting and dropping only a repeated direction keep the network strongly
   connected.

Coordinates.  Node positions are projected to local metres with an equirectangular
projection (a local tangent plane) about the centre ``(lat0, lon0)`` of the bounding box (of
the used ways' nodes when there is no box): ``x = R cos(lat0) (lon - lon0)``, ``y = R (lat -
lat0)``, angles in radians, ``R = 6 371 008.8 m`` (the mean Earth radius); ``x`` points east
and ``y`` north.  Lengths are measured in the same plane.  Over an extract a few kilometres
across the distances are off by well under 1 %; boxes crossing the antimeridian are not
supported.  Coordinates and lengths are rounded to 0.01 m, and a length is at least 0.01 m
(two distinct OSM nodes may share a position).

Node ids are the OSM node ids; link ids are the default ones of
:meth:`~app.engine.Network.default_link_id`, ``"{origin}->{destination}"``.  Data imported from
OpenStreetMap is (c) OpenStreetMap contributors under the Open Database License 1.0; what is
shipped or published from it must say so (:data:`OSM_ATTRIBUTION`).

Examples
--------
>>> xml = '''<osm version="0.6">
...   <node id="1" lat="42.3600" lon="-71.0900"/>
...   <node id="2" lat="42.3609" lon="-71.0900"/>
...   <node id="3" lat="42.3618" lon="-71.0900"/>
...   <way id="10"><nd ref="1"/><nd ref="2"/><nd ref="3"/><tag k="highway" v="residential"/></way>
... </osm>'''
>>> data = osm_network_data(parse_osm(xml))
>>> [node["id"] for node in data["nodes"]], [link["id"] for link in data["links"]]
(['1', '3'], ['1->3', '3->1'])
>>> data["links"][0]["length"], data["links"][0]["kind"]
(200.15, 'street')
"""

from __future__ import annotations

import heapq
import io
import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import IO, Any, Final, Literal

import numpy as np
import numpy.typing as npt
from scipy import sparse
from scipy.sparse import csgraph

from app.engine._validation import real_number
from app.engine.network import Network

__all__ = [
    "EARTH_RADIUS_M",
    "OSM_ATTRIBUTION",
    "PATH_HIGHWAYS",
    "STREET_HIGHWAYS",
    "BBox",
    "OsmExtract",
    "OsmWay",
    "highway_kind",
    "osm_network_data",
    "parse_osm",
    "read_osm",
]

Kind = Literal["street", "path"]
FloatArray = npt.NDArray[np.float64]

OSM_ATTRIBUTION: Final = "© OpenStreetMap contributors, ODbL 1.0"
EARTH_RADIUS_M: Final = 6_371_008.8

STREET_HIGHWAYS: Final = frozenset(
    {
        "trunk",
        "trunk_link",
        "primary",
        "primary_link",
        "secondary",
        "secondary_link",
        "tertiary",
        "tertiary_link",
        "unclassified",
        "residential",
        "living_street",
        "service",
        "road",
    }
)
PATH_HIGHWAYS: Final = frozenset({"pedestrian", "footway", "path", "cycleway", "track"})

_EXCLUDED_SERVICE: Final = frozenset(
    {"parking", "parking_aisle", "driveway", "emergency_access", "drive-through"}
)
_FORWARD: Final = frozenset({"yes", "true", "1"})
_BACKWARD: Final = frozenset({"-1", "reverse"})
_MIN_LENGTH_M: Final = 0.01


@dataclass(frozen=True)
class BBox:
    """A latitude/longitude box in degrees, bounds included.

    Parameters
    ----------
    west, south, east, north : float
        Longitudes in ``[-180, 180]`` with ``west < east``; latitudes in ``[-90, 90]`` with
        ``south < north``.

    Raises
    ------
    ValueError
        If a bound is not a finite number or is out of range; the message names it.

    Examples
    --------
    >>> BBox.parse("-71.0939,42.3626,-71.0891,42.3659").contains(42.364, -71.09)
    True
    """

    west: float
    south: float
    east: float
    north: float

    def __post_init__(self) -> None:
        for name, limit in (("west", 180.0), ("south", 90.0), ("east", 180.0), ("north", 90.0)):
            value = real_number(getattr(self, name), f"bbox {name}")
            if not (math.isfinite(value) and -limit <= value <= limit):
                raise ValueError(f"bbox {name} must be in [-{limit:g}, {limit:g}], got {value}")
            object.__setattr__(self, name, value)
        if not self.west < self.east:
            raise ValueError(f"bbox west ({self.west}) must be less than east ({self.east})")
        if not self.south < self.north:
            raise ValueError(f"bbox south ({self.south}) must be less than north ({self.north})")

    @classmethod
    def parse(cls, text: str) -> BBox:
        """A box from ``"WEST,SOUTH,EAST,NORTH"`` (degrees; the OSM API's order).

        Parameters
        ----------
        text : str
            Four comma-separated numbers.

        Returns
        -------
        BBox

        Raises
        ------
        ValueError
            If `text` is not four numbers or they do not make a box.
        """
        parts = text.split(",") if isinstance(text, str) else []
        if len(parts) != 4:
            raise ValueError(f"bbox must be WEST,SOUTH,EAST,NORTH, got {text!r}")
        try:
            west, south, east, north = (float(p) for p in parts)
        except ValueError:
            raise ValueError(
                f"bbox must be four numbers WEST,SOUTH,EAST,NORTH, got {text!r}"
            ) from None
        return cls(west, south, east, north)

    def contains(self, lat: float, lon: float) -> bool:
        """Whether ``(lat, lon)`` lies in the box, bounds included."""
        return self.south <= lat <= self.north and self.west <= lon <= self.east

    @property
    def centre(self) -> tuple[float, float]:
        """``(lat, lon)`` of the box's centre."""
        return (self.south + self.north) / 2.0, (self.west + self.east) / 2.0


@dataclass(frozen=True)
class OsmWay:
    """One OSM way: its id, node references in order, and tags."""

    id: str
    nodes: tuple[str, ...]
    tags: Mapping[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class OsmExtract:
    """The parts of an OSM file the importer uses.

    Attributes
    ----------
    nodes : mapping of str to (float, float)
        ``(lat, lon)`` in degrees of every node, by OSM id.
    ways : tuple of OsmWay
        The ways in file order.
    bounds : BBox or None
        The file's ``<bounds>``, if it has one.
    """

    nodes: Mapping[str, tuple[float, float]]
    ways: tuple[OsmWay, ...]
    bounds: BBox | None = None


def _coordinate(elem: ET.Element, key: str, limit: float) -> float:
    raw = elem.get(key)
    where = f"osm {elem.tag} {elem.get('id', '')!s}".rstrip()
    if raw is None:
        raise ValueError(f"{where}: missing {key!r}")
    try:
        value = float(raw)
    except ValueError:
        raise ValueError(f"{where}: {key}={raw!r} is not a number") from None
    if not (math.isfinite(value) and -limit <= value <= limit):
        raise ValueError(f"{where}: {key}={raw!r} is out of range")
    return value


def _parse_stream(stream: IO[bytes]) -> OsmExtract:
    nodes: dict[str, tuple[float, float]] = {}
    ways: list[OsmWay] = []
    bounds: BBox | None = None
    root: ET.Element | None = None
    depth = 0
    try:
        for event, elem in ET.iterparse(stream, events=("start", "end")):
            if event == "start":
                if root is None:
                    root = elem
                    if elem.tag != "osm":
                        raise ValueError(f"osm: the root element is <{elem.tag}>, not <osm>")
                depth += 1
                continue
            depth -= 1
            if depth != 1:
                continue
            deleted = elem.get("action") == "delete" or elem.get("visible") == "false"
            if elem.tag == "node" and not deleted:
                node_id = elem.get("id")
                if not node_id:
                    raise ValueError("osm node without an id")
                nodes[node_id] = (_coordinate(elem, "lat", 90.0), _coordinate(elem, "lon", 180.0))
            elif elem.tag == "way" and not deleted:
                way_id = elem.get("id")
                if not way_id:
                    raise ValueError("osm way without an id")
                refs = tuple(nd.get("ref", "") for nd in elem.iter("nd"))
                tags = {t.get("k", ""): t.get("v", "") for t in elem.iter("tag")}
                ways.append(OsmWay(way_id, refs, tags))
            elif elem.tag == "bounds" and bounds is None:
                bounds = BBox(
                    _coordinate(elem, "minlon", 180.0),
                    _coordinate(elem, "minlat", 90.0),
                    _coordinate(elem, "maxlon", 180.0),
                    _coordinate(elem, "maxlat", 90.0),
                )
            assert root is not None
            root.clear()
    except ET.ParseError as exc:
        raise ValueError(f"osm: not well-formed XML: {exc}") from None
    if root is None:
        raise ValueError("osm: the document is empty")
    return OsmExtract(nodes, tuple(ways), bounds)


def parse_osm(xml: str | bytes) -> OsmExtract:
    """Nodes, ways and bounds of an OSM XML document held in memory.

    Parameters
    ----------
    xml : str or bytes
        The document (OSM API 0.6 XML, as exported by openstreetmap.org, Overpass or JOSM).
        Elements marked ``action="delete"`` or ``visible="false"`` are skipped.

    Returns
    -------
    OsmExtract

    Raises
    ------
    ValueError
        If `xml` is not a str or bytes, is not well-formed XML, its root is not ``<osm>``, or a
        node or the bounds lack a valid coordinate (the message names the element).
    """
    if isinstance(xml, str):
        xml = xml.encode("utf-8")
    if not isinstance(xml, bytes):
        raise ValueError(f"xml must be a str or bytes, got {type(xml).__name__}")
    return _parse_stream(io.BytesIO(xml))


def read_osm(path: str | os.PathLike[str]) -> OsmExtract:
    """Nodes, ways and bounds of an OSM XML file, read as a stream.

    Parameters
    ----------
    path : str or path-like
        The ``.osm`` file.

    Returns
    -------
    OsmExtract

    Raises
    ------
    OSError
        If the file cannot be read.
    ValueError
        As :func:`parse_osm`.
    """
    with open(path, "rb") as stream:
        return _parse_stream(stream)


def highway_kind(tags: Mapping[str, str]) -> Kind | None:
    """The link kind of a way from its tags, or ``None`` if the importer drops it.

    Parameters
    ----------
    tags : mapping of str to str
        The way's OSM tags.

    Returns
    -------
    {"street", "path"} or None
        See step 1 of the module notes.

    Examples
    --------
    >>> highway_kind({"highway": "secondary"}), highway_kind({"highway": "footway"})
    ('street', 'path')
    >>> highway_kind({"highway": "steps"}) is None
    True
    >>> highway_kind({"highway": "pedestrian", "area": "yes"}) is None
    True
    """
    highway = tags.get("highway")
    if tags.get("area") == "yes" or tags.get("access") in ("no", "private"):
        return None
    if highway in STREET_HIGHWAYS:
        if highway == "service" and tags.get("service") in _EXCLUDED_SERVICE:
            return None
        return "street"
    if highway in PATH_HIGHWAYS:
        return "path"
    return None


def _direction(tags: Mapping[str, str], kind: Kind) -> int | None:
    """+1 one-way along the way, -1 against it, 0 two-way, None to drop the way."""
    if kind == "path":
        return 0
    oneway = tags.get("oneway")
    if oneway is None:
        return 1 if tags.get("junction") in ("roundabout", "circular") else 0
    oneway = oneway.strip().lower()
    if oneway in _FORWARD:
        return 1
    if oneway in _BACKWARD:
        return -1
    if oneway == "reversible":
        return None
    return 0


@dataclass(frozen=True)
class _Segment:
    """``a -> b`` if not ``both``, else both ways; node indices."""

    a: int
    b: int
    kind: Kind
    both: bool

    def arcs(self) -> list[tuple[int, int]]:
        return [(self.a, self.b), (self.b, self.a)] if self.both else [(self.a, self.b)]


@dataclass(frozen=True)
class _Chain:
    nodes: tuple[int, ...]
    kind: Kind
    both: bool


def _node_sort_key(node_id: str) -> tuple[int, int | str]:
    try:
        return 0, int(node_id)
    except ValueError:
        return 1, node_id


def _segments(extract: OsmExtract, bbox: BBox | None) -> tuple[list[str], list[_Segment]]:
    """Node ids (sorted) and the merged directed segments inside the box (steps 1-3)."""
    arcs: dict[tuple[str, str, Kind], set[tuple[str, str]]] = {}
    for way in extract.ways:
        kind = highway_kind(way.tags)
        if kind is None:
            continue
        direction = _direction(way.tags, kind)
        if direction is None:
            continue
        kept = [
            ref in extract.nodes and (bbox is None or bbox.contains(*extract.nodes[ref]))
            for ref in way.nodes
        ]
        for i in range(len(way.nodes) - 1):
            a, b = way.nodes[i], way.nodes[i + 1]
            if not (kept[i] and kept[i + 1]) or a == b:
                continue
            key = (min(a, b), max(a, b), kind)
            pair = arcs.setdefault(key, set())
            if direction >= 0:
                pair.add((a, b))
            if direction <= 0:
                pair.add((b, a))
    ids = sorted({n for a, b, _ in arcs for n in (a, b)}, key=_node_sort_key)
    index = {node_id: i for i, node_id in enumerate(ids)}
    segments: list[_Segment] = []
    for (a, b, kind), pair in sorted(
        arcs.items(), key=lambda item: (index[item[0][0]], index[item[0][1]], item[0][2])
    ):
        if len(pair) == 2:
            segments.append(_Segment(index[a], index[b], kind, True))
        else:
            (o, d) = next(iter(pair))
            segments.append(_Segment(index[o], index[d], kind, False))
    return ids, segments


def _largest_scc(n: int, segments: list[_Segment]) -> list[_Segment]:
    """The segments of the largest strongly connected component (step 4)."""
    arcs = np.array([arc for s in segments for arc in s.arcs()], dtype=np.intp).reshape(-1, 2)
    graph = sparse.csr_matrix((np.ones(arcs.shape[0]), (arcs[:, 0], arcs[:, 1])), shape=(n, n))
    _, label = csgraph.connected_components(graph, directed=True, connection="strong")
    label = np.asarray(label)
    sizes = np.bincount(label)
    inner = label[arcs[:, 0]] == label[arcs[:, 1]]
    arc_counts = np.bincount(label[arcs[inner, 0]], minlength=sizes.size)
    first = np.full(sizes.size, n)
    np.minimum.at(first, label, np.arange(n))
    best = int(np.lexsort((first, -arc_counts, -sizes))[0])
    if sizes[best] < 2:
        raise ValueError("osm: no two nodes inside the box can reach each other")
    return [s for s in segments if label[s.a] == best and label[s.b] == best]


def _chains(n: int, segments: list[_Segment]) -> list[_Chain]:
    """Chains of segments between junctions (step 5), each oriented along its flow."""
    incident: list[list[int]] = [[] for _ in range(n)]
    for k, s in enumerate(segments):
        incident[s.a].append(k)
        incident[s.b].append(k)

    def other(k: int, v: int) -> int:
        s = segments[k]
        return s.b if s.a == v else s.a

    def is_junction(v: int) -> bool:
        inc = incident[v]
        if len(inc) != 2:
            return len(inc) > 0
        s, t = segments[inc[0]], segments[inc[1]]
        if other(inc[0], v) == other(inc[1], v) or s.kind != t.kind or s.both != t.both:
            return True
        return not s.both and (s.b == v) == (t.b == v)

    junction = [is_junction(v) for v in range(n)]
    visited = [False] * len(segments)
    chains: list[_Chain] = []

    def walk(start: int, k: int) -> None:
        nodes = [start]
        v, forward = start, True
        first = segments[k]
        while True:
            visited[k] = True
            s = segments[k]
            if not s.both and s.b == v:
                forward = False
            v = other(k, v)
            nodes.append(v)
            if junction[v] or v == start:
                break
            k = next(j for j in incident[v] if j != k)
        if not first.both and not forward:
            nodes.reverse()
        chains.append(_Chain(tuple(nodes), first.kind, first.both))

    for v in range(n):
        if junction[v]:
            for k in incident[v]:
                if not visited[k]:
                    walk(v, k)
    for k, s in enumerate(segments):
        if not visited[k]:
            walk(s.a, k)
    return chains


def _cumulative(xy: FloatArray, nodes: tuple[int, ...]) -> list[float]:
    pts = xy[list(nodes)]
    steps = np.hypot(*np.diff(pts, axis=0).T)
    return [0.0, *np.cumsum(steps).tolist()]


def _place(chains: list[_Chain], xy: FloatArray) -> dict[tuple[int, int], tuple[float, Kind]]:
    """Directed links ``(origin, destination) -> (length, kind)`` without repeats (step 6)."""
    links: dict[tuple[int, int], tuple[float, Kind]] = {}
    heap: list[tuple[bool, bool, float, tuple[int, ...], int, _Chain]] = []
    counter = 0

    def push(chain: _Chain) -> None:
        nonlocal counter
        length = _cumulative(xy, chain.nodes)[-1]
        key = (len(chain.nodes) > 2, chain.kind != "street", length, chain.nodes, counter)
        heapq.heappush(heap, (*key, chain))
        counter += 1

    for chain in chains:
        push(chain)
    while heap:
        *_, chain = heapq.heappop(heap)
        nodes = chain.nodes
        arcs = [(nodes[0], nodes[-1])]
        if chain.both:
            arcs.append((nodes[-1], nodes[0]))
        clash = nodes[0] == nodes[-1] or any(arc in links for arc in arcs)
        cum = _cumulative(xy, nodes)
        if clash and len(nodes) > 2:
            half = cum[-1] / 2.0
            m = min(range(1, len(nodes) - 1), key=lambda i: (abs(cum[i] - half), i))
            push(_Chain(nodes[: m + 1], chain.kind, chain.both))
            push(_Chain(nodes[m:], chain.kind, chain.both))
            continue
        for arc in arcs:
            if arc[0] != arc[1] and arc not in links:
                links[arc] = (cum[-1], chain.kind)
    return links


def _project(lat_lon: Iterable[tuple[float, float]], centre: tuple[float, float]) -> FloatArray:
    lat0, lon0 = (math.radians(c) for c in centre)
    ll = np.radians(np.array(list(lat_lon), dtype=np.float64).reshape(-1, 2))
    x = EARTH_RADIUS_M * math.cos(lat0) * (ll[:, 1] - lon0)
    y = EARTH_RADIUS_M * (ll[:, 0] - lat0)
    return np.stack([x, y], axis=1)


def osm_network_data(
    extract: OsmExtract, *, bbox: BBox | None = None
) -> dict[str, list[dict[str, Any]]]:
    """A network in the JSON shape of :meth:`Network.from_dict` from an OSM extract.

    Parameters
    ----------
    extract : OsmExtract
        From :func:`read_osm` or :func:`parse_osm`.
    bbox : BBox, optional
        Clip to this box; by default to the extract's bounds, or not at all if it has none.

    Returns
    -------
    dict
        ``{"nodes": [{"id", "x", "y"}, ...], "links": [{"id", "origin", "destination",
        "length", "kind"}, ...]}``: a strongly connected network without self-loops or
        repeated links, nodes in increasing OSM id, links by origin then destination.  The
        steps and the projection are in the module notes.

    Raises
    ------
    ValueError
        If `extract` or `bbox` has the wrong type, no street or path segment lies inside the
        box, or no two of its nodes can reach each other.
    """
    if not isinstance(extract, OsmExtract):
        raise ValueError(f"extract must be an OsmExtract, got {type(extract).__name__}")
    if bbox is not None and not isinstance(bbox, BBox):
        raise ValueError(f"bbox must be a BBox or None, got {type(bbox).__name__}")
    box = bbox if bbox is not None else extract.bounds
    ids, segments = _segments(extract, box)
    if not segments:
        raise ValueError("osm: no street or path segment lies inside the box")
    lat_lon = [extract.nodes[i] for i in ids]
    if box is not None:
        centre = box.centre
    else:
        lats, lons = zip(*lat_lon, strict=True)
        centre = ((min(lats) + max(lats)) / 2.0, (min(lons) + max(lons)) / 2.0)
    xy = _project(lat_lon, centre)

    segments = _largest_scc(len(ids), segments)
    links = _place(_chains(len(ids), segments), xy)
    used = sorted({v for arc in links for v in arc})
    nodes = [
        {"id": ids[v], "x": round(float(xy[v, 0]), 2), "y": round(float(xy[v, 1]), 2)} for v in used
    ]
    out = [
        {
            "id": Network.default_link_id(ids[o], ids[d]),
            "origin": ids[o],
            "destination": ids[d],
            "length": max(round(length, 2), _MIN_LENGTH_M),
            "kind": kind,
        }
        for (o, d), (length, kind) in sorted(links.items())
    ]
    return {"nodes": nodes, "links": out}
