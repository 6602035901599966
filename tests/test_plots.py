"""The figures: valid PNGs of the requested pixel size, written atomically, with the paper's colours."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
import shapely
from matplotlib.image import imread

from interkey.evaluation.metrics import precision_recall
from interkey.viz import results as plots

SIZE = (480, 360)

# A 2 x 2 block town: roads on a 100 m grid, one building, and a route along y = 0 then x = 100.
SEGMENTS = np.array(
    [[[x0, y], [x0 + 100.0, y]] for y in (0.0, 100.0, 200.0) for x0 in (0.0, 100.0)]
    + [[[x, y0], [x, y0 + 100.0]] for x in (0.0, 100.0, 200.0) for y0 in (0.0, 100.0)]
)
GT = np.concatenate([np.column_stack((np.arange(0.0, 100.0), np.zeros(100))),
                     np.column_stack((np.full(100, 100.0), np.arange(0.0, 100.0)))])  # fmt: skip


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


def _count(path: Path, hex_colour: str) -> int:
    """Pixels within a small tolerance of a colour (antialiased edges blend)."""
    img = imread(path)[..., :3]
    rgb = np.array([int(hex_colour[i : i + 2], 16) for i in (1, 3, 5)]) / 255.0
    return int((np.abs(img - rgb).max(axis=2) < 0.1).sum())


def test_plot_localization(tmp_path):
    est = GT.copy()
    est[:20] = np.nan  # no estimate yet
    est[20:120, 1] += 1.0  # < 2 m: blue
    est[120:, 1] += 20.0  # >= 10 m: black
    buildings = [np.array([[20.0, 20.0], [80.0, 20.0], [80.0, 80.0], [20.0, 80.0]]),
                 shapely.box(120.0, 20.0, 180.0, 80.0)]  # fmt: skip
    path = tmp_path / "loc.png"
    out = plots.plot_localization(
        path, road_segments_G=SEGMENTS, buildings=buildings, gt_xy=GT, est_xy=est, size_px=SIZE, dpi=80
    )
    assert out == path and _png_size(path) == SIZE
    assert _count(path, plots.BUILDING_FACE) > 1000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["loc.png"]  # no temporary left
    # The trajectory takes the colour of its error class (the legend alone has a few pixels of each).
    common = {"road_segments_G": SEGMENTS, "gt_xy": GT, "size_px": SIZE, "dpi": 80}
    good = plots.plot_localization(tmp_path / "good.png", est_xy=GT + 1.0, **common)  # errors 1.4 m
    bad = plots.plot_localization(tmp_path / "bad.png", est_xy=GT + 9.0, **common)  # errors 12.7 m
    blue, black = plots.ERROR_COLOURS[0], plots.ERROR_COLOURS[3]
    assert _count(good, blue) > _count(bad, blue) + 300
    assert _count(bad, black) > _count(good, black) + 300
    assert _count(path, blue) > _count(bad, blue) + 100


def test_plot_localization_checks_shapes(tmp_path):
    common = {"gt_xy": GT, "est_xy": GT}
    with pytest.raises(ValueError):
        plots.plot_localization(tmp_path / "x.png", road_segments_G=SEGMENTS, errors=np.zeros(3), **common)
    with pytest.raises(ValueError):
        plots.plot_localization(tmp_path / "x.png", road_segments_G=np.zeros((2, 3)), **common)
    assert not (tmp_path / "x.png").exists()


def test_plot_matches(tmp_path):
    query = np.array([[1.0, 1.0], [99.0, 2.0], [100.0, 98.0], [np.nan, np.nan]])
    match = np.array([[0.0, 0.0], [100.0, 0.0], [0.0, 200.0], [0.0, 0.0]])
    is_true = np.array([True, True, False, False])
    path = plots.plot_matches(
        tmp_path / "sub" / "matches.png",
        road_segments_G=SEGMENTS,
        gt_xy=GT,
        query_xy_G=query,
        match_xy_G=match,
        is_true=is_true,
        map_xy_G=SEGMENTS.reshape(-1, 2),
        size_px=SIZE,
        dpi=80,
    )
    assert _png_size(path) == SIZE
    for colour in (plots.TRUE_COLOUR, plots.FALSE_COLOUR, plots.TRAJECTORY_COLOUR, plots.OBSERVED_COLOUR):
        assert _count(path, colour) > 5, colour
    common = {"road_segments_G": SEGMENTS, "gt_xy": GT, "query_xy_G": query, "size_px": SIZE, "dpi": 80}
    all_false = plots.plot_matches(
        tmp_path / "false.png", match_xy_G=match, is_true=np.zeros(4, bool), **common
    )
    assert _count(path, plots.TRUE_COLOUR) > _count(all_false, plots.TRUE_COLOUR) + 50
    assert _count(all_false, plots.FALSE_COLOUR) > _count(path, plots.FALSE_COLOUR) + 50
    with pytest.raises(ValueError):
        plots.plot_matches(tmp_path / "y.png", road_segments_G=SEGMENTS, gt_xy=GT, query_xy_G=query,
                           match_xy_G=match[:2], is_true=is_true)  # fmt: skip


def test_plot_curves(tmp_path):
    rng = np.random.default_rng(1)
    y = rng.random(50) < 0.6
    d = np.where(y, 20.0, 40.0) + rng.normal(0.0, 6.0, 50)
    path = plots.plot_curves(
        tmp_path / "curves.png",
        recall_topn_by_method={"interkey": np.linspace(0.6, 0.9, 10), "brisk": np.linspace(0.2, 0.4, 10)},
        pr_by_method={"interkey": precision_recall(d, y), "brisk": precision_recall(d[::-1], y)},
        size_px=(600, 260),
        dpi=80,
    )
    assert _png_size(path) == (600, 260)
    for method in ("interkey", "brisk"):
        assert _count(path, plots.METHOD_COLOURS[method]) > 100, method
    # No data at all is a valid (empty) figure, not a crash.
    empty = plots.plot_curves(tmp_path / "empty.png", recall_topn_by_method={}, pr_by_method={}, size_px=SIZE)
    assert _png_size(empty) == SIZE


def test_plot_sequence_draws_the_buildings_on_the_matches_figure(tmp_path, monkeypatch):
    # The matches figure gets the same roads and buildings as the localization figure.
    seen: dict[str, dict] = {}
    building = np.array([[20.0, 20.0], [80.0, 20.0], [80.0, 80.0], [20.0, 80.0]])
    monkeypatch.setattr(plots, "map_background", lambda data, gt, margin: (SEGMENTS, [building]))
    for name in ("plot_localization", "plot_matches", "plot_curves"):
        monkeypatch.setattr(plots, name, lambda path, _n=name, **kw: seen.setdefault(_n, kw) and path)
    ev = type("Ev", (), {})()
    ev.gt_xy, ev.est_xy, ev.errors = GT, GT, np.zeros(len(GT))
    ev.query_xy, ev.top1_xy, ev.top1_true = GT[:2], GT[:2], np.ones(2, bool)
    ev.matches_intersections, ev.recall_topn, ev.pr = True, np.ones(10), None
    plots.plot_sequence(tmp_path, "07", {"interkey": ev}, data=None, intersections_xy=GT[:2])
    assert seen["plot_matches"]["buildings"] == [building]
    assert seen["plot_localization"]["buildings"] == [building]


@pytest.mark.parametrize(
    ("corner_xy", "expected"),
    [
        ((-9.0, -9.0), "upper left"),  # the upper right holds the one stray point
        ((9.0, 9.0), "upper left"),
        ((-9.0, 9.0), "lower left"),
    ],
)
def test_the_legend_goes_to_the_corner_with_fewest_points(corner_xy, expected):
    from matplotlib.figure import Figure

    ax = Figure().add_subplot()
    ax.set_xlim(-10.0, 10.0)
    ax.set_ylim(-10.0, 10.0)
    rng = np.random.default_rng(0)
    crowd = np.asarray(corner_xy) + rng.uniform(-0.5, 0.5, (50, 2))
    stray = np.array([[8.0, 8.0], [-8.0, 8.5], [-8.5, 8.0], [8.0, -8.0]])[
        : 4 if corner_xy == (-9.0, 9.0) else 1
    ]
    assert plots._clearest_corner(ax, [crowd, stray]) == expected
    # A trajectory along three sides leaves the fourth corner: the lower right one.
    edge = np.linspace(-9.5, 9.5, 40)
    sides = [np.column_stack((edge, np.full(40, 9.5))), np.column_stack((np.full(40, -9.5), edge)),
             np.column_stack((edge[:15], np.full(15, -9.5)))]  # fmt: skip
    assert plots._clearest_corner(ax, sides) == "lower right"


def test_the_figures_of_several_sequences_drawn_on_two_processes_are_those_drawn_in_one(tmp_path):
    from types import SimpleNamespace

    ev = SimpleNamespace(
        gt_xy=GT, est_xy=GT + 3.0, errors=np.full(len(GT), 3.0 * np.sqrt(2.0)),
        query_xy=GT[::50], top1_xy=GT[::50], top1_true=np.array([True, False, True, True]),
        matches_intersections=True, recall_topn=np.linspace(0.5, 1.0, 10),
        pr=precision_recall(np.array([10.0, 20.0, 30.0, 40.0]), np.array([True, False, True, True])),
    )  # fmt: skip
    figures = {
        s: {"evaluations": {"interkey": ev}, "data": None, "intersections_xy": GT[:2]} for s in ("00", "07")
    }
    one = plots.plot_sequences(tmp_path / "one", figures, workers=1)
    two = plots.plot_sequences(tmp_path / "two", figures, workers=2)
    assert [p.name for p in one] == [p.name for p in two]
    assert sorted(p.name for p in one) == sorted(
        f"{kind}_{s}{tail}" for s in ("00", "07") for kind, tail in
        (("localization", "_interkey.png"), ("matches", "_interkey.png"), ("curves", ".png"))
    )  # fmt: skip
    for a, b in zip(one, two, strict=True):
        assert a.read_bytes() == b.read_bytes(), a.name
