"""A seeded region of many procedural towns written as one ``.osm.pbf`` (the large map of the scale
benchmarks).

The region is a K_rows x K_cols array of tiles :data:`PITCH_M` apart around 49.0 N, 8.4 E (the
centre moves a little with the seed). Tile (i, j) holds one town of :mod:`interkey.sim.town`
whose layout is drawn from the tile's own seed: a lattice of 5 to 9 street corners per side,
160-250 m apart (jitter in proportion), its own rotation, removed edges, cul-de-sacs, diagonals,
parks and houses. Neighbouring towns are joined by a tertiary road between their facing main-road
ends, so that long ways cross the map. With the ``paper`` road preset a tile has 20-110
intersections (about 60 on average): ``--tiles 40x40`` gives about 100 000.

Output is deterministic (same seed and tile count, same bytes): objects are written town by town
(nodes, ways, relations of each town; node, way and relation ids counting up across the region
from 1, 1 000 000 001 and 2 000 000 001), every object with version 1 and the fixed timestamp of
:data:`interkey.sim.town.TIMESTAMP`.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from ..bounds import check_region
from ..errors import InterkeyError
from ..fileio import atomic_file
from ..geo import Projection
from .town import TIMESTAMP, _Town

PITCH_M = 2600.0
"""Distance between the centres of neighbouring tiles, metres (the largest town is ~2.3 km wide)."""

WAY_ID0 = 1_000_000_000
RELATION_ID0 = 2_000_000_000

_TILES = re.compile(r"^\s*(\d+)\s*[xX]\s*(\d+)\s*$")


def parse_tiles(text: str) -> tuple[int, int]:
    """``"KxL"`` -> (K, L), both at least 1; anything else is an :class:`InterkeyError`."""
    m = _TILES.match(text)
    if not m or int(m.group(1)) < 1 or int(m.group(2)) < 1:
        raise InterkeyError(f"--tiles: expected ROWSxCOLS such as 4x4, got {text!r}")
    check_region(int(m.group(1)), int(m.group(2)))
    return int(m.group(1)), int(m.group(2))


def region_town(seed: int, i: int, j: int) -> _Town:
    """The town of tile (i, j) of the region of ``seed``, generated, in its own metres."""
    rng = np.random.default_rng([seed, i, j, 0x1E61])
    town = _Town(
        f"interkey-region:{seed}:{i}:{j}",
        grid=int(rng.integers(5, 10)),
        spacing_m=float(rng.uniform(160.0, 250.0)),
    )
    town.lattice()
    town.streets()
    town.blocks()
    return town


def write_region(
    path: str | Path,
    tiles: tuple[int, int],
    seed: int = 0,
    *,
    progress: Callable[[int, int], None] | None = None,
) -> Path:
    """Write the region of ``tiles`` = (rows, cols) towns of ``seed`` to ``path`` (``.osm.pbf``,
    ``.osm`` or ``.osm.bz2``) atomically; returns the path. ``progress(done, total)`` counts towns."""
    import osmium  # deferred like the reader's

    rows, cols = tiles
    if seed < 0:
        raise InterkeyError(f"region seed must be non-negative, got {seed}")
    p = Path(path)
    if not p.name.lower().endswith((".osm.pbf", ".osm", ".osm.bz2")):
        raise InterkeyError(f"{p}: a region is written as .osm.pbf, .osm or .osm.bz2")
    rng = np.random.default_rng([seed, 0x5E610])
    proj = Projection(round(49.0 + rng.uniform(-0.05, 0.05), 4), round(8.4 + rng.uniform(-0.05, 0.05), 4))
    stamp = datetime.fromisoformat(TIMESTAMP.replace("Z", "+00:00"))
    suffix = "".join(p.suffixes[-2:]) if p.name.lower().endswith((".osm.pbf", ".osm.bz2")) else ".osm"
    node0, way0, rel0 = 0, WAY_ID0, RELATION_ID0
    ends: dict[tuple[int, int], dict[str, int]] = {}  # main-road ends of each town, by side
    with atomic_file(p, suffix=suffix) as tmp:
        writer = osmium.SimpleWriter(str(tmp))
        try:
            for i in range(rows):
                for j in range(cols):
                    town = region_town(seed, i, j)
                    offset = np.array([(j - (cols - 1) / 2.0) * PITCH_M, ((rows - 1) / 2.0 - i) * PITCH_M])
                    xy = np.asarray(town.osm.nodes) + offset
                    _write_town(writer, town, proj.inverse(xy), (node0, way0, rel0), stamp)
                    ends[i, j] = {side: node0 + n for side, n in _main_ends(town, xy - offset).items()}
                    node0 += len(town.osm.nodes)
                    way0 += len(town.osm.ways)
                    rel0 += len(town.osm.relations)
                    if progress is not None:
                        progress(i * cols + j + 1, rows * cols)
            _link_towns(writer, ends, rows, cols, way0, stamp)
        finally:
            writer.close()
    return p


def _write_town(writer, town: _Town, latlon, ids: tuple[int, int, int], stamp: datetime) -> None:  # type: ignore[no-untyped-def]
    """The nodes, ways and relations of one town, ids counting on from ``ids`` (node, way,
    relation offsets)."""
    import osmium

    node0, way0, rel0 = ids
    lat, lon = latlon
    for k, (la, lo) in enumerate(zip(lat.tolist(), lon.tolist(), strict=True), start=1):
        writer.add_node(
            osmium.osm.mutable.Node(id=node0 + k, location=(lo, la), version=1, timestamp=stamp, tags={})
        )
    for k, (refs, tags) in enumerate(town.osm.ways, start=1):
        writer.add_way(
            osmium.osm.mutable.Way(
                id=way0 + k, nodes=[node0 + r for r in refs], version=1, timestamp=stamp,
                tags=dict(sorted(tags.items())),
            )
        )  # fmt: skip
    for k, (members, tags) in enumerate(town.osm.relations, start=1):
        mem = [("w", way0 + (r - 10_000_000), role) for _, r, role in members]
        writer.add_relation(
            osmium.osm.mutable.Relation(
                id=rel0 + k, members=mem, version=1, timestamp=stamp, tags=dict(sorted(tags.items()))
            )
        )


def _main_ends(town: _Town, xy: np.ndarray) -> dict[str, int]:
    """The town-local node ids of the outer ends of its tertiary main roads, keyed by the side of
    the town they point to (``"E"``, ``"W"``, ``"N"``, ``"S"``)."""
    out: dict[str, int] = {}
    for refs, tags in town.osm.ways:
        if tags.get("highway") != "tertiary":
            continue
        for end in (refs[0], refs[-1]):
            x, y = xy[end - 1]
            side = ("E" if x > 0 else "W") if abs(x) >= abs(y) else ("N" if y > 0 else "S")
            if side not in out or abs(xy[out[side] - 1]).max() < max(abs(x), abs(y)):
                out[side] = end
    return out


def _link_towns(
    writer: Any, ends: dict[tuple[int, int], dict[str, int]], rows: int, cols: int, way0: int, stamp: datetime
) -> None:
    """Tertiary roads joining the facing main-road ends of neighbouring towns (east-west, then
    north-south), written after the towns (their nodes exist already)."""
    import osmium

    k = way0
    for i in range(rows):
        for j in range(cols):
            for (di, dj), (a, b) in (((0, 1), ("E", "W")), ((1, 0), ("S", "N"))):
                other = ends.get((i + di, j + dj))
                if other is None or a not in ends[i, j] or b not in other:
                    continue
                k += 1
                tags = {"highway": "tertiary", "name": f"Landstraße {i}-{j}{a}", "lanes": "2"}
                writer.add_way(
                    osmium.osm.mutable.Way(
                        id=k, nodes=[ends[i, j][a], other[b]], version=1, timestamp=stamp, tags=tags
                    )
                )
