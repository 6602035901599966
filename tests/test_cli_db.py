"""Smoke tests of `interkey build-db`, `interkey db info` and `interkey describe` on a tiny map."""

from __future__ import annotations

import pytest

from clihelp import run_cli_capture
from interkey.database.ikdb import load_database
from synthetic import write_tiny_map

_run = run_cli_capture


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return write_tiny_map(tmp_path_factory.mktemp("map"))


def _info(text: str) -> dict[str, str]:
    return dict(line.split(": ", 1) for line in text.splitlines() if ": " in line)


def test_build_db_and_info(tiny, tmp_path, capsys):
    roads, _, _ = tiny
    db_path = tmp_path / "tiny.npz"
    code, out, err = _run(["build-db", str(roads), "-o", str(db_path)], capsys)
    assert code == 0, err
    assert db_path.is_file() and f"wrote {db_path}" in out
    info = _info(out)
    assert info["method"] == "interkey" and info["intersections"] == "4" and info["descriptor_bytes"] == "36"
    assert info["keypoints"] == "15"  # one per branch: three four-way junctions x 4 + one T x 3
    code, out, _ = _run(["db", "info", str(db_path)], capsys)
    assert code == 0
    info = _info(out)
    for key in ("method", "intersections", "keypoints", "descriptor_bytes", "symmetric_share", "no_keypoint",
                "projection", "schema"):  # fmt: skip
        assert key in info
    assert info["symmetric_share"] == "0.750" and info["no_keypoint"] == "0 (none)"
    db = load_database(db_path)
    assert db.config["roads"]["preset"] == "drive" and len(db) == 15


def test_build_db_with_a_baseline_and_options(tiny, tmp_path, capsys):
    roads, buildings, _ = tiny
    db_path = tmp_path / "sc.npz"
    code, out, err = _run(
        ["build-db", str(roads), "-o", str(db_path), "--method", "scan-context",
         "--buildings", str(buildings), "--roads", "drive"], capsys)  # fmt: skip
    assert code == 0, err
    info = _info(out)
    assert info["method"] == "scan-context" and info["descriptor_bytes"] == "60" and info["keypoints"] == "4"
    assert info["road_preset"] == "drive"


def test_errors_are_one_line_and_exit_2(tiny, tmp_path, capsys):
    roads, _, _ = tiny
    code, _, err = _run(["build-db", str(roads), "-o", str(tmp_path / "x.npz"), "--method", "orb"], capsys)
    assert code == 2 and "interkey, scan-context, brisk" in err
    assert not (tmp_path / "x.npz").exists()
    bogus = tmp_path / "bogus.npz"
    bogus.write_text("hello")
    code, _, err = _run(["db", "info", str(bogus)], capsys)
    assert code == 2 and "bogus.npz" in err


def test_describe_draws_a_png(tiny, tmp_path, capsys):
    roads, _, _ = tiny
    db_path = tmp_path / "tiny.npz"
    assert _run(["build-db", str(roads), "-o", str(db_path)], capsys)[0] == 0
    db = load_database(db_path)
    t_node = int(db.site_node_id[db.site_branches == 3][0])
    png = tmp_path / "t.png"
    code, out, err = _run(["describe", str(roads), f"--node={t_node}", "--out", str(png)], capsys)
    assert code == 0, err
    assert "3 branches, 1 keypoint(s)" in out
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
    four = int(db.site_node_id[db.site_branches == 4][0])
    code, out, err = _run(
        ["describe", str(roads), f"--node={four}", "--out", str(png), "--keypoint", "3"], capsys
    )
    assert code == 0 and "4 keypoint(s)" in out, err
    code, _, err = _run(
        ["describe", str(roads), f"--node={four}", "--out", str(png), "--keypoint", "5"], capsys
    )
    assert code == 2 and "has 4 keypoint(s)" in err
    code, _, err = _run(["describe", str(roads), "--node=12345", "--out", str(tmp_path / "n.png")], capsys)
    assert code == 2 and "12345" in err and not (tmp_path / "n.png").exists()


def test_db_export_writes_rfc7946_keypoints(tiny, tmp_path, capsys):
    import math

    from geocheck import kinds, read_rfc7946

    roads, _, _ = tiny
    db_path = tmp_path / "tiny.npz"
    assert _run(["build-db", str(roads), "-o", str(db_path)], capsys)[0] == 0
    out = tmp_path / "keypoints.geojson"
    code, stdout, err = _run(["db", "export", str(db_path), "--geojson", str(out)], capsys)
    assert code == 0, err
    assert f"wrote {out}: 15 keypoints, 0 intersections without one" in stdout
    db = load_database(db_path)
    points = kinds(read_rfc7946(out), "keypoint")
    assert [p["properties"]["node_id"] for p in points] == db.node_id.tolist()
    assert sum(p["properties"]["symmetric"] for p in points) == 12
    for p, (lat, lon), yaw in zip(points, db.latlon, db.yaw, strict=True):
        assert p["geometry"]["coordinates"] == [round(lon, 8), round(lat, 8)]
        assert p["properties"]["yaw_deg"] == pytest.approx(math.degrees(yaw), abs=0.01)
    assert _run(["db", "export", str(tmp_path / "missing.npz"), "-o", str(out)], capsys)[0] == 2
