"""The Python API (`docs/api.md`): its example run word for word on a simulated drive through the
embedded town, written in the KITTI layout; the names of `interkey`, and what its defaults are."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import interkey
from interkey.config import Config
from interkey.datasets.sim import SimulatedSequence
from interkey.errors import InputFileError, InterkeyError
from interkey.lidar.keyframes import select_keyframes
from interkey.osm.read import read_map
from interkey.sim.export import write_kitti
from interkey.sim.town import write_town

DOCS = Path(__file__).resolve().parents[1] / "docs" / "api.md"

EXAMPLE = """
import interkey
cfg = interkey.Config()
db = interkey.build_database(interkey.read_map("town.osm"), cfg)
seq = interkey.read_sequence("sequence/")          # a KITTI-layout folder
result = interkey.localize(seq, db, cfg)
print(result.poses[-1])                            # x, y (metres, frame G), yaw (rad)
"""


@pytest.fixture(scope="module")
def town_drive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder with ``town.osm`` (the embedded town, seed 1) and ``sequence/``: a 300 m drive
    through it (true labels, drifting odometry; its keyframes' scans), as KITTI."""
    root = tmp_path_factory.mktemp("api")
    write_town(root / "town.osm", seed=1)
    cfg = Config()
    sim = dataclasses.replace(cfg.sim, label_error_scale=0.0)
    seq = SimulatedSequence.random(read_map(root / "town.osm"), 300.0, sim, name="drive")
    write_kitti(seq, root / "sequence", keyframes=select_keyframes(seq.odometry, cfg.keyframes))
    return root


@pytest.fixture(scope="module")
def example(town_drive: Path) -> dict[str, object]:
    """The names the example of docs/api.md leaves behind, run in ``town_drive`` (its relative
    paths), and what it printed (``"stdout"``)."""
    assert EXAMPLE.strip() in DOCS.read_text(encoding="utf-8")
    names: dict[str, object] = {}
    out = io.StringIO()
    with pytest.MonkeyPatch.context() as mp, contextlib.redirect_stdout(out):
        mp.chdir(town_drive)
        exec(compile(EXAMPLE, "docs/api.md", "exec"), names)
    names["stdout"] = out.getvalue()
    return names


def test_the_example_localizes_the_drive(example: dict[str, object]) -> None:
    result, seq, db = example["result"], example["seq"], example["db"]
    assert isinstance(result, interkey.RunResult) and isinstance(db, interkey.Database)
    assert isinstance(seq, interkey.datasets.kitti.KittiSequence)
    assert len(result.queries) >= 10 and sum(q.accepted for q in result.queries) >= 3
    # Ground truth in the database's frame G, through the georeference the export wrote.
    assert seq.ground_truth is not None and seq.georef is not None
    truth = seq.georef.poses_in(db.projection, seq.ground_truth)
    assert result.poses.shape == truth.shape == (len(seq), 3)
    located = np.isfinite(result.poses[:, 0])
    assert located.sum() >= len(seq) // 3 and located[-1]
    error_m = np.hypot(*(result.poses[located, :2] - truth[located, :2]).T)
    assert error_m.max() < 5.0
    yaw_error = np.angle(np.exp(1j * (result.poses[-1, 2] - truth[-1, 2])))
    assert abs(yaw_error) < np.radians(5.0)
    printed = [float(v) for v in re.findall(r"-?\d+\.\d*(?:e[-+]?\d+)?", str(example["stdout"]))]
    assert printed == pytest.approx(result.poses[-1].tolist(), abs=1e-6, rel=1e-6)


def test_defaults_are_the_configs_defaults(
    example: dict[str, object], town_drive: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``cfg=None`` is ``Config()``, for the build and the localization alike (which is
    :func:`interkey.pipeline.run`, with every keyword passed on)."""
    from interkey import api

    db = interkey.build_database(interkey.read_map(town_drive / "town.osm"))
    assert np.array_equal(db.bits, example["db"].bits)  # type: ignore[attr-defined]
    calls: list[tuple[object, ...]] = []
    monkeypatch.setattr(api, "run", lambda *args, **kw: calls.append((*args, kw)))
    prior = np.array([1.0, 2.0])
    interkey.localize(example["seq"], db, prior_xy=prior)  # type: ignore[arg-type]
    assert calls == [(example["seq"], db, Config(), {"prior_xy": prior, "map_data": None, "progress": None})]


def test_a_saved_database_loads(example: dict[str, object], tmp_path: Path) -> None:
    db = example["db"]
    assert isinstance(db, interkey.Database)
    loaded = interkey.load_database(db.save(tmp_path / "town.ikdb"))
    assert loaded.method == "interkey" and np.array_equal(loaded.bits, db.bits)


def test_read_sequence_is_the_command_lines_reader(town_drive: Path, tmp_path: Path) -> None:
    """The same detection and options as ``interkey localize --sequence PATH [--format ...]``:
    an option the format does not take, an unknown format and a folder that is no sequence are
    refused with the command line's words."""
    seq = interkey.read_sequence(town_drive / "sequence", "kitti", odometry="ground-truth")
    assert seq.ground_truth is not None and np.array_equal(seq.odometry, seq.ground_truth)
    with pytest.raises(InterkeyError, match="--label-field does not apply to kitti input"):
        interkey.read_sequence(town_drive / "sequence", label_field="label")
    with pytest.raises(InterkeyError, match="unknown input format 'las'"):
        interkey.read_sequence(town_drive / "sequence", "las")  # type: ignore[arg-type]
    with pytest.raises(InputFileError, match="not a sequence folder"):
        interkey.read_sequence(tmp_path)


def test_the_package_names_the_api() -> None:
    """Every name of ``interkey.__all__`` is there (and in ``dir``) and documented in docs/api.md;
    they are the stages' own objects, not copies."""
    from interkey import api, pipeline
    from interkey.database import ikdb

    text = DOCS.read_text(encoding="utf-8")
    for name in interkey.__all__:
        assert getattr(interkey, name) is not None and name in dir(interkey)
        assert f"`interkey.{name}" in text, name
    assert set(interkey.__all__) - {"__version__"} == set(api.__all__)
    assert interkey.read_map is read_map and interkey.load_database is ikdb.load_database
    assert interkey.Config is Config and interkey.RunResult is pipeline.RunResult
    with pytest.raises(AttributeError, match="has no attribute 'nowhere'"):
        interkey.nowhere  # noqa: B018


def test_localize_is_the_function_after_the_pipeline_is_imported() -> None:
    """``interkey.localize`` names the API's function, not a module, whatever was imported first
    (in a fresh interpreter); the pose algebra is ``interkey.pose``."""
    code = (
        "import interkey.pipeline, interkey, interkey.api as api\n"
        "from interkey.pose import Fix, track\n"
        "from interkey import localize\n"
        "assert interkey.localize is localize is api.localize and callable(track) and Fix\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
    assert interkey.localize is interkey.api.localize


def test_the_streamed_run_is_detect_then_match(
    example: dict[str, object], town_drive: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """localize matches each window's site as it is detected and keeps it without its imprints
    (bounded memory, benchmarks/bench_memory.py): the records are those of detecting every
    window first and matching them after, as the evaluation does."""
    from interkey.matching.match import Matcher
    from interkey.matching.verify import verifier_for
    from interkey.pipeline import map_geometry
    from interkey.query import detect_queries, match_queries, without_imprints

    monkeypatch.chdir(town_drive)  # the example's paths are relative to it
    result, seq, db = example["result"], example["seq"], example["db"]
    cfg = Config()
    matcher = Matcher(db, cfg)  # type: ignore[arg-type]
    verifier = verifier_for(matcher.method, map_geometry(None, db, cfg), cfg)  # type: ignore[arg-type]
    sites = detect_queries(seq, cfg)  # type: ignore[arg-type]
    records = match_queries(sites, matcher, cfg.match, verifier=verifier, odometry=seq.odometry)  # type: ignore[attr-defined]
    assert len(records) == len(result.queries)  # type: ignore[attr-defined]
    for a, b in zip(records, result.queries, strict=True):  # type: ignore[attr-defined]
        assert (a.index, a.accepted, a.reason, a.symmetric) == (b.index, b.accepted, b.reason, b.symmetric)
        assert [(c.index, c.distance, c.fit) for c in a.candidates] == [
            (c.index, c.distance, c.fit) for c in b.candidates
        ]
        assert (a.T_G_Lc is None) == (b.T_G_Lc is None)
        if a.T_G_Lc is not None:
            assert (a.T_G_Lc.x, a.T_G_Lc.y, a.T_G_Lc.yaw) == (b.T_G_Lc.x, b.T_G_Lc.y, b.T_G_Lc.yaw)
    slim = without_imprints(next(qs for qs in sites if qs.site is not None))
    assert slim.site is not None and slim.site.road.size == slim.site.building.size == 0


def test_methods_matched_site_by_site_get_the_records_each_gets_alone(
    example: dict[str, object], town_drive: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The benchmark matches each site with every method in turn (match_queries_by_method), so
    that InterKey and Scan Context, which both reach 40 m, share the site's mitigation: each
    method's records are those it gets alone, with one mitigation per site instead of two."""
    import interkey.methods
    from interkey.matching.match import Matcher
    from interkey.matching.verify import verifier_for
    from interkey.pipeline import map_geometry
    from interkey.query import detect_queries, match_queries, match_queries_by_method

    monkeypatch.chdir(town_drive)
    seq, db = example["seq"], example["db"]
    cfg = Config()
    sc_db = interkey.build_database(interkey.read_map("town.osm"), cfg, method="scan-context")
    matchers = {}
    for name, d in (("interkey", db), ("scan-context", sc_db)):
        m = Matcher(d, cfg)  # type: ignore[arg-type]
        matchers[name] = (m, verifier_for(m.method, map_geometry(None, d, cfg), cfg))  # type: ignore[arg-type]
    sites = detect_queries(seq, cfg)  # type: ignore[arg-type]
    detected = sum(qs.site is not None for qs in sites)
    assert detected >= 5
    calls: list[int] = []
    real = interkey.methods.mitigate_site

    def counted(*args: object, **kw: object) -> object:
        calls.append(1)
        return real(*args, **kw)  # type: ignore[arg-type]

    monkeypatch.setattr(interkey.methods, "mitigate_site", counted)
    together = match_queries_by_method(sites, matchers, cfg.match, odometry=seq.odometry)  # type: ignore[attr-defined]
    assert len(calls) == detected  # one mitigation per site, shared by the two methods
    calls.clear()
    for name, (m, v) in matchers.items():
        alone = match_queries(sites, m, cfg.match, verifier=v, odometry=seq.odometry)  # type: ignore[attr-defined]
        assert [(r.index, r.accepted, r.reason) for r in alone] == [
            (r.index, r.accepted, r.reason) for r in together[name]
        ]
        for a, b in zip(alone, together[name], strict=True):
            assert [(c.index, c.distance, c.fit) for c in a.candidates] == [
                (c.index, c.distance, c.fit) for c in b.candidates
            ]
            assert (a.T_G_Lc is None) == (b.T_G_Lc is None)
            if a.T_G_Lc is not None:
                assert (a.T_G_Lc.x, a.T_G_Lc.y, a.T_G_Lc.yaw) == (b.T_G_Lc.x, b.T_G_Lc.y, b.T_G_Lc.yaw)
    assert len(calls) == 2 * detected  # alone, each method mitigates every site itself
    assert any(r.accepted for r in together["interkey"])
