"""Warehouse graphs: node kinds, edges, shortest travel distances and next-hop tables.

A layout is a connected undirected graph. Every edge has a *length* in edge units (1 for
a plain hop); a worker of a kind takes ``length * edge_minutes[kind]`` minutes for it, so
shortest paths are the same for every kind and one next-hop table serves the whole
fleet. Distances and next hops are computed once per layout (numpy arrays).

Tie rule for equally short paths: the table is built by a shortest-path search *from the
target*, expanding each node's neighbours in a fixed order (for nodes with grid
coordinates: left, up, right, down; otherwise by node id) and keeping the first
predecessor found. On the ``grid-10x10`` preset this reproduces the authors' reference
next-hop table exactly, so workers stand where the reference simulator's workers stand.
"""

from __future__ import annotations

import heapq
import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np


class NodeKind(StrEnum):
    """What a node of the warehouse graph is."""

    SHELF = "shelf"  # a pick-up location
    AISLE = "aisle"  # a pathway node
    DROPOFF = "dropoff"
    CHARGER = "charger"


_KIND_ALIASES = {
    "S": NodeKind.SHELF,
    "shelf": NodeKind.SHELF,
    "pickup": NodeKind.SHELF,
    "P": NodeKind.AISLE,
    "aisle": NodeKind.AISLE,
    "pathway": NodeKind.AISLE,
    "D": NodeKind.DROPOFF,
    "dropoff": NodeKind.DROPOFF,
    "C": NodeKind.CHARGER,
    "charger": NodeKind.CHARGER,
    "charging": NodeKind.CHARGER,
}


class LayoutError(ValueError):
    """A layout definition that cannot be used."""


@dataclass(frozen=True, slots=True)
class Node:
    """One node of the graph; ``row``/``col`` are optional grid coordinates."""

    id: int
    kind: NodeKind
    row: int | None = None
    col: int | None = None


@dataclass(frozen=True)
class Layout:
    """A validated warehouse graph with its distance and next-hop tables.

    Node ids must be ``0..n-1`` (they index the matrices). ``edges`` are
    ``(a, b, length)`` triples with ``length > 0``. ``dropoffs`` lists every drop-off
    (default: ``(dropoff,)``; ``dropoff`` is always the first of them): a route ends at the
    drop-off nearest to its last pick-up (ties: the first in ``dropoffs``).
    """

    name: str
    nodes: tuple[Node, ...]
    edges: tuple[tuple[int, int, float], ...]
    dropoff: int
    chargers: tuple[int, ...]
    description: str = ""
    dropoffs: tuple[int, ...] = ()
    _adjacency: tuple[tuple[tuple[int, float], ...], ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self._check_nodes()
        adj = self._adjacency_lists()
        self._check_sites()
        for i, lst in enumerate(adj):

            def rank(nb: tuple[int, float], u: int = i) -> tuple[int, int]:
                return self._neighbour_rank(u, nb[0])

            lst.sort(key=rank)
        object.__setattr__(self, "_adjacency", tuple(tuple(lst) for lst in adj))
        self._check_connected()

    def _check_nodes(self) -> None:
        n = len(self.nodes)
        if n == 0:
            raise LayoutError(f"layout {self.name!r}: it has no nodes")
        for i, node in enumerate(self.nodes):
            if node.id != i:
                raise LayoutError(
                    f"layout {self.name!r}: node ids must be 0..{n - 1} in order; position {i} holds node {node.id}"
                )

    def _adjacency_lists(self) -> list[list[tuple[int, float]]]:
        """Each node's (neighbour, length) list from the checked edges, in the order the edges are listed."""
        n = len(self.nodes)
        adj: list[list[tuple[int, float]]] = [[] for _ in range(n)]
        seen: set[tuple[int, int]] = set()
        for a, b, length in self.edges:
            for end in (a, b):
                if not 0 <= end < n:
                    raise LayoutError(f"layout {self.name!r}: edge ({a}, {b}) references unknown node {end}")
            if a == b:
                raise LayoutError(f"layout {self.name!r}: edge ({a}, {b}) is a self-loop")
            if not (length > 0 and np.isfinite(length)):
                raise LayoutError(f"layout {self.name!r}: edge ({a}, {b}) has non-positive travel time {length}")
            key = (min(a, b), max(a, b))
            if key in seen:
                raise LayoutError(f"layout {self.name!r}: edge ({a}, {b}) is listed twice")
            seen.add(key)
            adj[a].append((b, float(length)))
            adj[b].append((a, float(length)))
        return adj

    def _check_sites(self) -> None:
        """The drop-offs (``dropoffs`` is set, the first being ``dropoff``), chargers and shelves."""
        n = len(self.nodes)
        drops = tuple(self.dropoffs) or (self.dropoff,)
        if drops[0] != self.dropoff:
            raise LayoutError(
                f"layout {self.name!r}: drop-off {self.dropoff} must be the first of the drop-offs {list(drops)}"
            )
        if len(set(drops)) != len(drops):
            raise LayoutError(f"layout {self.name!r}: drop-offs {list(drops)} list a node twice")
        for d in drops:
            if not 0 <= d < n:
                raise LayoutError(f"layout {self.name!r}: drop-off references unknown node {d}")
            if self.nodes[d].kind is not NodeKind.DROPOFF:
                raise LayoutError(f"layout {self.name!r}: drop-off node {d} is not of kind 'dropoff'")
        object.__setattr__(self, "dropoffs", drops)
        for c in self.chargers:
            if not 0 <= c < n:
                raise LayoutError(f"layout {self.name!r}: charger references unknown node {c}")
        if not self.shelf_nodes:
            raise LayoutError(f"layout {self.name!r}: it has no shelf (pick-up) nodes")

    def _check_connected(self) -> None:
        n = len(self.nodes)
        reached = {0}
        stack = [0]
        while stack:
            u = stack.pop()
            for v, _ in self._adjacency[u]:
                if v not in reached:
                    reached.add(v)
                    stack.append(v)
        if len(reached) != n:
            missing = sorted(set(range(n)) - reached)
            raise LayoutError(
                f"layout {self.name!r}: the graph is disconnected; "
                f"nodes {missing[:10]}{'...' if len(missing) > 10 else ''} cannot be reached from node 0"
            )

    def _neighbour_rank(self, u: int, v: int) -> tuple[int, int]:
        a, b = self.nodes[u], self.nodes[v]
        if a.row is not None and a.col is not None and b.row is not None and b.col is not None:
            dr, dc = b.row - a.row, b.col - a.col
            if dc < 0:
                return (0, v)
            if dr < 0:
                return (1, v)
            if dc > 0:
                return (2, v)
            return (3, v)
        return (0, v)

    # ------------------------------------------------------------------ properties
    @property
    def n(self) -> int:
        return len(self.nodes)

    @cached_property
    def shelf_nodes(self) -> tuple[int, ...]:
        return tuple(nd.id for nd in self.nodes if nd.kind is NodeKind.SHELF)

    def neighbours(self, u: int) -> tuple[tuple[int, float], ...]:
        return self._adjacency[u]

    @cached_property
    def _tables(self) -> tuple[np.ndarray, np.ndarray]:
        n = self.n
        dist = np.full((n, n), np.inf)
        nxt = np.zeros((n, n), dtype=np.int64)
        for target in range(n):
            d = dist[:, target]
            d[target] = 0.0
            nxt[target, target] = target
            settled = np.zeros(n, dtype=bool)
            heap: list[tuple[float, int, int]] = [(0.0, 0, target)]
            seq = 1
            while heap:
                du, _, u = heapq.heappop(heap)
                if settled[u]:
                    continue
                settled[u] = True
                for v, length in self._adjacency[u]:
                    nd = du + length
                    if nd < d[v] - 1e-9:
                        d[v] = nd
                        nxt[v, target] = u
                        heapq.heappush(heap, (nd, seq, v))
                        seq += 1
        return dist, nxt

    @property
    def distance(self) -> np.ndarray:
        """``distance[a, b]``: shortest path length from a to b in edge units."""
        return self._tables[0]

    @property
    def next_hop(self) -> np.ndarray:
        """``next_hop[a, b]``: first node after a on the path followed from a to b."""
        return self._tables[1]

    @cached_property
    def hop_length(self) -> np.ndarray:
        """``hop_length[a, b]``: the length of the first edge on the path from a to b (the edge
        ``a -> next_hop[a, b]``; 0 when ``a == b``), for the vectorised movement."""
        dense = np.zeros((self.n, self.n), dtype=np.float64)
        for a, b, length in self.edges:
            dense[a, b] = dense[b, a] = float(length)
        return dense[np.arange(self.n)[:, None], self.next_hop]

    @cached_property
    def nearest_charger(self) -> np.ndarray:
        """Per node, the nearest charger (-1 when the layout has none)."""
        if not self.chargers:
            return np.full(self.n, -1, dtype=np.int64)
        ch = np.array(self.chargers)
        return ch[np.argmin(self.distance[:, ch], axis=1)]

    @cached_property
    def to_charger(self) -> np.ndarray:
        """Per node, the distance (edge units) to its nearest charger (inf when none)."""
        if not self.chargers:
            return np.full(self.n, np.inf)
        return self.distance[:, list(self.chargers)].min(axis=1)

    @cached_property
    def nearest_dropoff(self) -> np.ndarray:
        """Per node, the drop-off nearest to it (ties: the first in ``dropoffs``)."""
        d = np.array(self.dropoffs, dtype=np.int64)
        return d[np.argmin(self.distance[:, d], axis=1)]

    @cached_property
    def to_dropoff(self) -> np.ndarray:
        """Per node, the distance (edge units) to its nearest drop-off."""
        return self.distance[np.arange(self.n), self.nearest_dropoff]

    def edge_length(self, a: int, b: int) -> float:
        for v, length in self._adjacency[a]:
            if v == b:
                return length
        raise LayoutError(f"layout {self.name!r}: no edge between {a} and {b}")

    # ------------------------------------------------------------------ (de)serialise
    def to_dict(self) -> dict[str, Any]:
        """The documented JSON layout format (see ``docs/layouts.md``)."""
        return {
            "name": self.name,
            "description": self.description,
            "nodes": [
                {
                    k: v
                    for k, v in (("id", nd.id), ("kind", nd.kind.value), ("row", nd.row), ("col", nd.col))
                    if v is not None
                }
                for nd in self.nodes
            ],
            "edges": [[a, b] if length == 1.0 else [a, b, length] for a, b, length in self.edges],
            "dropoff": self.dropoff,
            "chargers": list(self.chargers),
            # written only with several, so a one-drop-off layout keeps its dict (and model fingerprint)
            **({"dropoffs": list(self.dropoffs)} if len(self.dropoffs) > 1 else {}),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, name: str | None = None) -> Layout:
        """Build a layout from the documented JSON format (also reads the authors' layout.json)."""
        nodes, edges = _read_graph(data)
        dropoff, dropoffs = _read_dropoffs(data, nodes)
        chargers = data.get("chargers", data.get("charging_nodes"))
        if chargers is None:
            chargers = [nd.id for nd in nodes if nd.kind is NodeKind.CHARGER]
        known = {nd.id for nd in nodes}
        for c in chargers:
            if int(c) not in known:
                raise LayoutError(f"layout: charger references unknown node {c}")
        try:
            drop_ids = tuple(int(d) for d in (dropoffs if dropoffs is not None else [dropoff]))
        except (TypeError, ValueError):
            raise LayoutError(
                f"layout: drop-off ids must be integers, got {dropoffs if dropoffs is not None else dropoff!r}"
            ) from None
        for d in drop_ids:
            if d not in known:
                raise LayoutError(f"layout: drop-off references unknown node {d}")
        return cls(
            name=str(name or data.get("name") or "custom"),
            nodes=tuple(nodes),
            edges=edges,
            dropoff=drop_ids[0],
            chargers=tuple(int(c) for c in chargers),
            description=str(data.get("description", "")),
            dropoffs=drop_ids,
        )

    @classmethod
    def from_file(cls, path: str | Path) -> Layout:
        p = Path(path)
        try:
            data = json.loads(p.read_text())
        except OSError as exc:
            raise LayoutError(f"layout file {p}: cannot be read ({exc.strerror})") from None
        except json.JSONDecodeError as exc:
            raise LayoutError(f"layout file {p}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
        return cls.from_dict(data, name=data.get("name") or p.stem)


# ---------------------------------------------------------------------- presets
def _read_graph(data: Mapping[str, Any]) -> tuple[list[Node], tuple[tuple[int, int, float], ...]]:
    """The nodes (sorted by id) and edges of a layout's JSON form (:meth:`Layout.from_dict`)."""
    try:
        raw_nodes = data["nodes"]
        raw_edges = data["edges"]
    except (KeyError, TypeError) as exc:
        raise LayoutError(f"layout: missing field {exc}") from None
    nodes: list[Node] = []
    try:
        for rn in sorted(raw_nodes, key=lambda r: int(r["id"])):
            kind_raw = rn.get("kind", rn.get("type"))
            if kind_raw not in _KIND_ALIASES:
                raise LayoutError(f"layout: node {rn.get('id')} has unknown kind {kind_raw!r}")
            nodes.append(
                Node(
                    id=int(rn["id"]),
                    kind=_KIND_ALIASES[kind_raw],
                    row=None if rn.get("row") is None else int(rn["row"]),
                    col=None if rn.get("col") is None else int(rn["col"]),
                )
            )
        edges = tuple((int(e[0]), int(e[1]), float(e[2]) if len(e) > 2 else 1.0) for e in raw_edges)
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        if isinstance(exc, LayoutError):
            raise
        raise LayoutError(f"layout: malformed node or edge ({exc})") from None
    return nodes, edges


def _read_dropoffs(data: Mapping[str, Any], nodes: list[Node]) -> tuple[Any, Any]:
    """The ``dropoff`` and ``dropoffs`` fields of a layout's JSON form as given (ids not yet checked);
    without either, every node of kind dropoff."""
    dropoff = data.get("dropoff", data.get("dropoff_node"))
    dropoffs = data.get("dropoffs")
    if dropoffs is None and isinstance(dropoff, list):
        dropoffs = dropoff
    if dropoffs is not None:
        if not isinstance(dropoffs, list) or not dropoffs:
            raise LayoutError("layout: dropoffs must be a non-empty list of node ids")
        if dropoff is not None and not isinstance(dropoff, list) and dropoffs[0] != dropoff:
            raise LayoutError(f"layout: dropoff {dropoff} must be the first of dropoffs {dropoffs}")
        dropoff = dropoffs[0]
    drops = [nd.id for nd in nodes if nd.kind is NodeKind.DROPOFF]
    if dropoff is None:
        if not drops:
            raise LayoutError("layout: it has no drop-off node")
        dropoff, dropoffs = drops[0], drops  # default: every node of kind dropoff
    return dropoff, dropoffs


def _aisle_grid(rows: int, cols: int, name: str, description: str) -> Layout:
    """Shelf columns between two cross-aisles: rows 0 and ``rows-1`` are aisles, the rows
    between are shelf nodes joined only vertically; id = ``cols*row + col``. Drop-off at node 0
    (row 0, col 0); chargers at the other two ends of the cross-aisles that touch column 0 /
    row 0: node ``cols-1`` (row 0, last col) and node ``cols*(rows-1)`` (last row, col 0)."""
    last = rows - 1
    chargers = {cols - 1, cols * last}
    nodes: list[Node] = []
    edges: list[tuple[int, int, float]] = []
    for r in range(rows):
        for c in range(cols):
            nid = cols * r + c
            if nid == 0:
                kind = NodeKind.DROPOFF
            elif nid in chargers:
                kind = NodeKind.CHARGER
            elif r in (0, last):
                kind = NodeKind.AISLE
            else:
                kind = NodeKind.SHELF
            nodes.append(Node(nid, kind, r, c))
            if r in (0, last) and c + 1 < cols:
                edges.append((nid, nid + 1, 1.0))
            if r + 1 < rows:
                edges.append((nid, nid + cols, 1.0))
    return Layout(
        name=name,
        nodes=tuple(nodes),
        edges=tuple(edges),
        dropoff=0,
        chargers=tuple(sorted(chargers)),
        description=description,
    )


def grid_layout(rows: int = 10, cols: int = 10) -> Layout:
    """The authors' grid (``grid-10x10``): 8 shelf rows between two cross-aisles, 80 shelf nodes."""
    return _aisle_grid(
        rows,
        cols,
        f"grid-{rows}x{cols}",
        "The authors' implementation: a grid, rows 0 and last are cross-aisles, shelf nodes "
        "joined only vertically; drop-off at node 0, chargers at the two other cross-aisle corners.",
    )


def corridor_layout(corridors: int = 9, locations: int = 20) -> Layout:
    """The paper's text (``corridors-9x20``): ``corridors`` corridors of ``locations`` pick-up nodes.

    Row 0 is the bottom cross-aisle, row ``locations+1`` the top one; column c is corridor c.
    Drop-off bottom-left (row 0, col 0); chargers bottom-right (row 0, last col) and top-left
    (top row, col 0). Node id = ``corridors*row + col``; 30 s per edge at the baseline.
    """
    return _aisle_grid(
        locations + 2,
        corridors,
        f"corridors-{corridors}x{locations}",
        "The paper's text: 9 shelf corridors x 20 pick-up locations between two cross-aisles; "
        "drop-off bottom-left, chargers bottom-right and top-left.",
    )


def block_grid(
    rows: int,
    cols: int,
    aisle_rows: Sequence[int],
    dropoffs: Sequence[tuple[int, int]],
    chargers: Sequence[tuple[int, int]],
    name: str,
    description: str,
) -> Layout:
    """A grid of shelf blocks: the ``aisle_rows`` are cross-aisles (joined left-right), every
    other row holds shelf nodes; every column is joined top-bottom (a shelf node only to the
    nodes above and below it, as in ``grid-10x10``). id = ``cols*row + col``; drop-offs and
    chargers are ``(row, col)`` cells of the cross-aisles, the first drop-off is ``dropoff``."""
    aisles = set(aisle_rows)
    drop_ids = [cols * r + c for r, c in dropoffs]
    charger_ids = {cols * r + c for r, c in chargers}
    for r, c in (*dropoffs, *chargers):
        if r not in aisles or not 0 <= c < cols:
            raise LayoutError(f"layout {name!r}: ({r}, {c}) is not a cross-aisle cell")
    nodes: list[Node] = []
    edges: list[tuple[int, int, float]] = []
    for r in range(rows):
        for c in range(cols):
            nid = cols * r + c
            if nid in drop_ids:
                kind = NodeKind.DROPOFF
            elif nid in charger_ids:
                kind = NodeKind.CHARGER
            elif r in aisles:
                kind = NodeKind.AISLE
            else:
                kind = NodeKind.SHELF
            nodes.append(Node(nid, kind, r, c))
            if r in aisles and c + 1 < cols:
                edges.append((nid, nid + 1, 1.0))
            if r + 1 < rows:
                edges.append((nid, nid + cols, 1.0))
    return Layout(
        name=name,
        nodes=tuple(nodes),
        edges=tuple(edges),
        dropoff=drop_ids[0],
        chargers=tuple(sorted(charger_ids)),
        description=description,
        dropoffs=tuple(drop_ids),
    )


def grid_20x20() -> Layout:
    """``grid-20x20``: 4x the baseline floor: 20 x 20, cross-aisles at rows 0, 7, 13 and 19 (three
    shelf blocks, 320 shelf nodes), drop-offs at front row cols 0 and 10 and back row col 10,
    chargers at the front-right, back-left and back-right corners and the middle of row 7."""
    return block_grid(
        20,
        20,
        (0, 7, 13, 19),
        ((0, 0), (0, 10), (19, 10)),
        ((0, 19), (19, 0), (19, 19), (7, 10)),
        "grid-20x20",
        "20 x 20 grid of three shelf blocks between four cross-aisles (rows 0, 7, 13, 19); "
        "3 drop-offs, 4 chargers (for the 50-worker scale preset).",
    )


def grid_30x30() -> Layout:
    """``grid-30x30``: 9x the baseline floor: 30 x 30, cross-aisles at rows 0, 7, 15, 22 and 29 (four
    shelf blocks, 750 shelf nodes), drop-offs at cols 0, 15 of the front row, col 15 of the
    middle aisle and cols 0, 15 of the back row, chargers at the four corners and both ends of
    the middle aisle."""
    return block_grid(
        30,
        30,
        (0, 7, 15, 22, 29),
        ((0, 0), (0, 15), (15, 15), (29, 0), (29, 15)),
        ((0, 29), (29, 29), (15, 0), (15, 29), (7, 29), (22, 0)),
        "grid-30x30",
        "30 x 30 grid of four shelf blocks between five cross-aisles (rows 0, 7, 15, 22, 29); "
        "5 drop-offs, 6 chargers (for the 100-worker scale preset).",
    )


_PRESETS = {
    "grid-10x10": grid_layout,
    "corridors-9x20": corridor_layout,
    "grid-20x20": grid_20x20,
    "grid-30x30": grid_30x30,
}
_CACHE: dict[str, Layout] = {}

PRESET_NAMES: tuple[str, ...] = tuple(_PRESETS)


def load_layout(spec: str | Path) -> Layout:
    """A preset by name (``grid-10x10``, ``corridors-9x20``, ``grid-20x20``, ``grid-30x30``) or a JSON layout file path.

    Layouts are cached by spec, so their tables are computed once per process.
    """
    key = str(spec)
    if key in _CACHE:
        return _CACHE[key]
    if key in _PRESETS:
        layout = _PRESETS[key]()
    elif key.endswith(".json") or Path(key).is_file():
        layout = Layout.from_file(key)
    else:
        raise LayoutError(
            f"unknown layout {key!r}: use a preset ({', '.join(PRESET_NAMES)}) or a path to a JSON layout file"
        )
    _CACHE[key] = layout
    return layout


def nodes_by_kind(layout: Layout, kinds: Iterable[NodeKind]) -> Sequence[int]:
    wanted = set(kinds)
    return [nd.id for nd in layout.nodes if nd.kind in wanted]
