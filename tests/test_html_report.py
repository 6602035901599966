"""The report's page ``index.html``: its pure builders on known coordinates, and the page of a
small simulated report opened in a real headless browser (Debian's Chromium; skipped where it is
not installed): the scripts ran, every layer is there, and the screenshot shows the map."""

from __future__ import annotations

import dataclasses
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import shapely
from matplotlib.image import imread

from interkey.geo import Projection
from interkey.viz import html_report as page
from interkey.viz.common import error_classes
from interkey.viz.results import BUILDING_FACE, ERROR_COLOURS, ROAD_COLOUR

WINDOW = (1280, 900)
NAN = np.nan

# ---------------------------------------------------------------------------------------------
# Pure functions: known coordinates, known SVG
# ---------------------------------------------------------------------------------------------


def test_path_data_of_known_coordinates() -> None:
    # Frame S: x east of the origin, y SOUTH of it (SVG's y points down), 0.1 m, no trailing zeros.
    assert page.path_data(np.array([[10.0, 20.0], [20.0, 20.0], [20.0, 30.0]]), origin=(10, 20)) == (
        "M0 0L10 0L10 -10"
    )
    assert page.path_data(np.array([[1.26, -0.04], [3.0, 4.5]]), origin=(0, 0)) == "M1.3 0L3 -4.5"
    # A NaN row breaks the line; a lone point between two NaN rows draws nothing.
    xy = np.array([[0, 0], [1, 0], [NAN, NAN], [5, 5], [NAN, NAN], [7, 7], [8, 8]], dtype=float)
    assert page.path_data(xy, origin=(0, 0)) == "M0 0L1 0M7 -7L8 -8"
    ring = np.array([[0, 0], [2, 0], [2, 2]], dtype=float)
    assert page.path_data(ring, origin=(0, 0), closed=True) == "M0 0L2 0L2 -2Z"
    assert page.segments_data(np.array([[[100, 200], [103, 204]]], dtype=float), origin=(100, 200)) == (
        "M0 0L3 -4"
    )
    square = shapely.Polygon([(0, 0), (4, 0), (4, 4), (0, 4)], [[(1, 1), (2, 1), (2, 2)]])
    d = page.polygon_data(square, origin=(0, 0))
    assert d.count("M") == 2 and d.count("Z") == 2 and d.startswith("M0 0L4 0L4 -4L0 -4L0 0Z")
    np.testing.assert_array_equal(page.to_svg(np.array([[3.0, 5.0]]), (1.0, 1.0)), [[2.0, -4.0]])


def test_error_classes_have_strict_bounds() -> None:
    got = error_classes(np.array([1.999, 2.0, 4.9, 5.0, 10.0, NAN]), (2.0, 5.0, 10.0))
    assert got.tolist() == [0, 1, 1, 2, 3, -1]
    assert page.class_names((2.0, 5.0, 10.0)) == ["< 2 m", "2–5 m", "5–10 m", "≥ 10 m"]


def test_trajectory_runs_join_segments_of_one_class() -> None:
    est = np.column_stack((np.arange(8.0), np.zeros(8)))
    errors = np.array([1, 1, 3, 3, NAN, 1, 1, 20], dtype=float)
    est[4] = NAN
    # Segment k joins frames k, k + 1 in the worse class of the two; none touches frame 4.
    runs = page.trajectory_runs(est, errors, gt_xy=est)
    assert runs == [(0, 0, 1), (1, 1, 3), (0, 5, 6), (3, 6, 7)]
    layer = page.trajectory_layer("interkey", est, errors, est, origin=(0, 0))
    paths = re.findall(r'<path class="run" data-class="(\d)" d="([^"]*)" stroke="([^"]*)"', layer)
    # Worse classes are drawn last, on top; each in Fig. 4's colour.
    assert [(int(c), col) for c, _, col in paths] == [
        (0, ERROR_COLOURS[0]), (0, ERROR_COLOURS[0]), (1, ERROR_COLOURS[1]), (3, ERROR_COLOURS[3]),
    ]  # fmt: skip
    assert [d for _, d, _ in paths] == ["M0 0L1 0", "M5 0L6 0", "M1 0L2 0L3 0", "M6 0L7 0"]
    # A step of the estimate much longer than the ground truth's is a jump to a new fix: not drawn.
    jump = est.copy()
    jump[5:] += [50.0, 0.0]
    assert page.trajectory_runs(jump, np.ones(8), gt_xy=est) == [(0, 0, 3), (0, 5, 7)]


def test_matches_are_split_into_accepted_and_refused() -> None:
    query = np.array([[0, 0], [10, 0], [20, 0]], dtype=float)
    match = np.array([[1, 0], [40, 40], [NAN, NAN]], dtype=float)
    svg = page.matches_layers(
        "interkey", query, match, np.array([True, False, False]), np.array([True, False, True]),
        np.array([30.0, 80.0, 90.0]), origin=(0, 0),
    )  # fmt: skip
    refused, accepted = svg.split('data-layer="accepted"')
    assert refused.count('<g class="match"') == 1 and 'data-true="0"' in refused
    assert accepted.count('<g class="match"') == 1 and 'data-true="1"' in accepted
    assert '<path d="M10 0L40 -40"' in refused and '<path d="M0 0L1 0"' in accepted
    assert "query 1: refused, false (Hamming distance 80, 50.0 m" in refused


def test_tables_md_becomes_html_tables() -> None:
    md = (
        "**Recall@TopN (%)**\n\n| Method | Source | Top 1 |\n|:---|:---|---:|\n"
        "| InterKey | simulated | 92.45 |\n| InterKey | published (real KITTI) | 67.81 |\n"
    )
    got = page.tables_html(md)
    assert got.startswith('<h3>Recall@TopN (%)</h3><div class="table"><table>')
    assert '<th>Method</th><th>Source</th><th class="num">Top 1</th>' in got
    assert '<tr><td>InterKey</td><td>simulated</td><td class="num">92.45</td></tr>' in got
    assert '<tr class="published"><td>InterKey</td>' in got
    assert page.tables_html("a < b") == "<p>a &lt; b</p>"


def test_latlon_readout_is_first_order_exact_within_two_km() -> None:
    proj = Projection(49.0, 8.4)
    origin = (120.0, -340.0)
    lat0, lon0, dlat_dx, dlat_dy, dlon_dx, dlon_dy = page.latlon_affine(proj, origin)
    d = np.array([[2000.0, 1500.0], [-1800.0, 2000.0], [0.0, -2000.0]])
    lat, lon = proj.inverse(np.asarray(origin) + d)
    approx_lat = lat0 + dlat_dx * d[:, 0] + dlat_dy * d[:, 1]
    approx_lon = lon0 + dlon_dx * d[:, 0] + dlon_dy * d[:, 1]
    assert np.max(np.abs(approx_lat - lat)) < 1e-5 and np.max(np.abs(approx_lon - lon)) < 1e-5


# ---------------------------------------------------------------------------------------------
# The page of a small report, in a headless browser
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """A report folder written by the code of `interkey evaluate`, `benchmark` and `demo`
    (``cli.eval_cmds._report``) for InterKey on a 500 m simulated drive through the embedded town
    (true labels, so that it localizes)."""
    from interkey.cli.eval_cmds import _report
    from interkey.config import Config
    from interkey.datasets.sim import SimulatedSequence
    from interkey.evaluation.accuracy import benchmark_sequence, prepare_map
    from interkey.osm.read import read_map
    from interkey.sim.town import write_town

    root = tmp_path_factory.mktemp("html_report")
    cfg = Config()
    data = read_map(write_town(root / "town.osm", seed=1))
    bundle = prepare_map(data, cfg, ("interkey",))
    seq = SimulatedSequence.random(
        data, 500.0, dataclasses.replace(cfg.sim, label_error_scale=0.0), name="drive"
    )
    runs = benchmark_sequence(seq, bundle, cfg)
    out = root / "report"
    _report(out, {seq.name: runs}, {seq.name: bundle}, cfg, label="a <small> drive", published=False)
    return {"out": out, "evaluation": runs["interkey"].evaluation}


def test_the_page_is_written_and_self_contained(report: dict) -> None:
    text = (report["out"] / "index.html").read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>") and "<title>a &lt;small&gt; drive</title>" in text
    # Nothing is fetched: every src / href is inline data or a link within the page.
    refs = re.findall(r'(?:src|href)\s*=\s*"([^"]*)"', text)
    assert refs and all(r.startswith(("data:", "#")) for r in refs), [r[:40] for r in refs]
    assert not re.search(r"<link\b|@import|url\(|https?://", text)
    # Every PNG of the folder is embedded, and the tables are there as HTML.
    pngs = sorted(p.name for p in report["out"].glob("*.png"))
    assert len(pngs) >= 3 and all(f"<figcaption>{n}</figcaption>" in text for n in pngs)
    assert text.count("data:image/png;base64,") == len(pngs)
    assert "<h3>Recall@TopN (%) of intersection matching and feature size (bytes)</h3>" in text


@pytest.fixture(scope="module")
def chromium() -> str:
    """Debian's Chromium, or skip (before the report is built)."""
    exe = shutil.which("chromium")
    if exe is None:
        pytest.skip("Debian's chromium is not installed (apt-get install -y chromium; .ci/run does)")
    return exe


def _run(exe: str, *args: str, tmp: Path) -> subprocess.CompletedProcess[str]:
    """Headless Chromium on ``args`` with a fresh profile in ``tmp``, no network of its own."""
    cmd = [
        exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        f"--user-data-dir={tmp / 'chromium-profile'}", f"--window-size={WINDOW[0]},{WINDOW[1]}", *args,
    ]  # fmt: skip
    return subprocess.run(cmd, capture_output=True, text=True, timeout=180, check=True)


def _map_box(dom: str) -> tuple[int, ...]:
    """Where the map is on the page (left, top, width, height; CSS pixels), as its script wrote."""
    found = re.search(r'data-box="([\d ]+)"', dom)
    assert found, "the page's script did not run"
    return tuple(int(v) for v in found.group(1).split())


def _pixels(img: np.ndarray, hex_colour: str) -> int:
    rgb = np.array([int(hex_colour[i : i + 2], 16) for i in (1, 3, 5)]) / 255.0
    return int((np.abs(img - rgb).max(axis=2) < 0.08).sum())


def test_the_page_in_a_headless_browser(chromium: str, report: dict, tmp_path: Path) -> None:
    index = (report["out"] / "index.html").resolve()
    ev = report["evaluation"]
    dom = _run(chromium, "--dump-dom", index.as_uri(), tmp=tmp_path).stdout
    # The script ran: it counted the maps, drew the scale bar and sized the markers to the zoom.
    assert 'data-maps-ready="1"' in dom
    assert re.search(r'<span class="label">\d+ k?m</span>', dom)
    assert not re.search(r'<circle[^>]* r="5" data-px="5"', dom)
    layers = re.findall(r'<g class="layer" data-layer="([a-z-]+)"', dom)
    assert layers == [key for key, _ in page.LAYERS]  # one method: every layer once, in order
    # One path per polyline of the error-coloured trajectory; one group per match with a map
    # intersection, split by the matcher's verdict.
    runs = page.trajectory_runs(ev.est_xy, ev.errors, gt_xy=ev.gt_xy)
    assert runs, "the drive localized no frame"
    group = '<g class="layer" data-layer="{}"'.format
    trajectory = dom.split(group("trajectory"))[1].split("</g>")[0]
    assert trajectory.count('<path class="run"') == len(runs)
    have = np.isfinite(ev.top1_xy).all(axis=1)
    refused = dom.split(group("refused"))[1].split(group("accepted"))[0]
    accepted = dom.split(group("accepted"))[1]
    assert refused.count('<g class="match"') == int((have & ~ev.top1_accepted).sum())
    assert accepted.count('<g class="match"') == int((have & ev.top1_accepted).sum())
    left, top, width, height = _map_box(dom)
    assert width > 1000 and height > 500 and top + height <= WINDOW[1]  # the map is on screen

    shot = tmp_path / "screenshot.png"
    _run(chromium, f"--screenshot={shot}", index.as_uri(), tmp=tmp_path)
    img = imread(shot)[..., :3]
    assert img.shape[:2] == (WINDOW[1], WINDOW[0])
    assert img.std() > 0.05 and len(np.unique((img * 255).astype(np.uint8).reshape(-1, 3), axis=0)) > 50
    area = img[top + 2 : top + height - 2, left + 2 : left + width - 2]
    for colour in (ROAD_COLOUR, BUILDING_FACE):
        assert _pixels(area, colour) > 200, colour
    # The trajectory's colours: every class it has a long stretch of shows on the map.
    est = np.asarray(ev.est_xy)
    for cls in {c for c, first, last in runs}:
        length = sum(
            float(np.linalg.norm(np.diff(est[a : b + 1], axis=0), axis=1).sum())
            for c, a, b in runs
            if c == cls
        )
        if length > 30.0:
            assert _pixels(area, page.class_colour(cls)) > 30, (cls, length)
    assert _pixels(area, ERROR_COLOURS[0]) > 100  # most of the drive is localized within 2 m


INTERACT = """<script>
(function () {
  var fig = document.querySelector("figure.ik-map-figure"), svg = fig.querySelector("svg.ik-map");
  var r = { home: svg.getAttribute("viewBox") }, b = svg.getBoundingClientRect();
  var cx = b.left + b.width / 2, cy = b.top + b.height / 2;
  function shown(layer, method) {
    var sel = 'g[data-layer="' + layer + '"]' + (method ? '[data-method="' + method + '"]' : "");
    var g = svg.querySelector(sel);
    return getComputedStyle(g).display !== "none";
  }
  svg.dispatchEvent(new WheelEvent("wheel", { deltaY: -1000, clientX: cx, clientY: cy, cancelable: true }));
  r.zoomed = svg.getAttribute("viewBox");
  var opts = { clientX: cx, clientY: cy, pointerId: 1, bubbles: true };
  svg.dispatchEvent(new PointerEvent("pointerdown", opts));
  svg.dispatchEvent(new PointerEvent("pointermove", Object.assign({}, opts, { clientX: cx + 100 })));
  svg.dispatchEvent(new PointerEvent("pointerup", Object.assign({}, opts, { clientX: cx + 100 })));
  r.panned = svg.getAttribute("viewBox");
  r.readout = fig.querySelector(".readout").textContent;
  fig.querySelector('button[data-zoom="home"]').click();
  r.reset = svg.getAttribute("viewBox");
  fig.querySelector('input[data-layer="roads"]').click();
  r.roads = shown("roads");
  r.before = [shown("trajectory", "interkey"), shown("trajectory", "other")];
  fig.querySelectorAll(".methods input")[1].click();
  r.after = [shown("trajectory", "interkey"), shown("trajectory", "other"), shown("accepted", "other")];
  document.body.dataset.check = JSON.stringify(r);
})();
</script>"""
"""Drives the page's own handlers with synthetic events: a wheel zoom at the map's centre, a
100 px drag, the reset button, the roads toggle and the second method's radio button."""


def test_pan_zoom_and_toggles_in_a_headless_browser(chromium: str, report: dict, tmp_path: Path) -> None:
    import html
    import json

    ev = report["evaluation"]
    other = dataclasses.replace(ev, method="other", est_xy=ev.gt_xy, errors=np.zeros(len(ev.gt_xy)))
    figure = page.map_figure(
        "0", {"interkey": ev, "other": other}, road_segments_G=np.zeros((0, 2, 2)), buildings=[],
        intersections_xy=np.zeros((0, 2)), projection=Projection(49.0, 8.4),
    )  # fmt: skip
    text = page.page_html("two methods", [("drive", figure)], "", []).replace("</body>", INTERACT + "</body>")
    (tmp_path / "two.html").write_text(text, encoding="utf-8")
    dom = _run(chromium, "--dump-dom", (tmp_path / "two.html").as_uri(), tmp=tmp_path).stdout
    found = re.search(r'data-check="([^"]*)"', dom)
    assert found, "the page's script or the check failed"
    r = json.loads(html.unescape(found.group(1)))
    home, zoomed, panned, reset = (
        np.array(r[k].split(), dtype=float) for k in ("home", "zoomed", "panned", "reset")
    )
    # The wheel zooms in by e^-1 (the largest step) about the cursor, which stays where it was
    # (to a pixel: a mouse event's position is whole pixels).
    pixel = home[2] / _map_box(dom)[2]
    assert zoomed[2] == pytest.approx(home[2] * np.exp(-1.0), rel=1e-6)
    np.testing.assert_allclose(zoomed[:2] + zoomed[2:] / 2, home[:2] + home[2:] / 2, atol=pixel)
    # Dragging 100 px to the right moves the view 100 px worth of metres to the west.
    assert zoomed[0] - panned[0] == pytest.approx(100.0 * zoomed[2] / _map_box(dom)[2], rel=2e-3)
    assert panned[1] == pytest.approx(zoomed[1]) and panned[2] == pytest.approx(zoomed[2])
    np.testing.assert_allclose(reset, home, atol=1e-6)
    assert re.fullmatch(r"x -?\d+\.\d m, y -?\d+\.\d m \(G\) · 4\d\.\d{5}°, \d\.\d{5}°", r["readout"])
    assert r["roads"] is False
    assert r["before"] == [True, False] and r["after"] == [False, True, True]
