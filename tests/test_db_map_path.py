"""A database finds its map from any folder (issue 37): `build-db` records the map's absolute
paths, the commands that read the map again take them, and the map's hash still proves it is the
map the database was built from."""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path

import pytest

from clihelp import run_cli
from interkey.config import Config
from interkey.database.ikdb import load_database
from interkey.errors import DatabaseError
from interkey.pipeline import map_geometry
from synthetic import write_tiny_map


@pytest.fixture
def built(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A database built in ``maps/`` from the relative path ``tiny_roads.geojson``; the current
    folder is then ``elsewhere/``."""
    maps = tmp_path / "maps"
    maps.mkdir()
    write_tiny_map(maps)
    monkeypatch.chdir(maps)
    assert run_cli(["build-db", "tiny_roads.geojson", "-o", "../town.ikdb", "-q"]) == 0
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "elsewhere")
    return tmp_path / "town.ikdb"


def test_a_relative_map_path_is_found_from_another_folder(built: Path) -> None:
    db = load_database(built)
    maps = built.parent / "maps"
    assert db.source == "tiny_roads.geojson"  # as given, for the user
    assert db.map_paths == (str(maps / "tiny_roads.geojson"), str(maps / "tiny_buildings.geojson"))
    assert db.map_inputs() == (maps / "tiny_roads.geojson", maps / "tiny_buildings.geojson")
    assert db.info()["map_files"] == ", ".join(db.map_paths)
    # The registration's map: read again, from elsewhere (before: "not at hand", features off).
    cfg = db.resolved_config()
    geometry = map_geometry(
        None, db, dataclasses.replace(cfg, register=dataclasses.replace(cfg.register, enabled=True))
    )
    assert geometry is not None


def test_the_found_map_is_still_checked_against_the_hash(built: Path) -> None:
    db = load_database(built)
    roads = built.parent / "maps" / "tiny_roads.geojson"
    roads.write_text(roads.read_text().replace("8.4", "8.40001", 1))  # the map regenerated
    cfg = db.resolved_config()
    with pytest.raises(DatabaseError, match="not the map this database was built from"):
        map_geometry(
            None, db, dataclasses.replace(cfg, register=dataclasses.replace(cfg.register, enabled=True))
        )


def test_an_older_database_reads_its_source_relative_to_the_current_folder(
    built: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """A file without ``map_paths`` (interkey before issue 37): ``source`` as given, as before."""
    db = dataclasses.replace(load_database(built), map_paths=None)
    assert db.map_inputs() is None  # tiny_roads.geojson is not in elsewhere/
    cfg = Config()
    with caplog.at_level(logging.WARNING, logger="interkey"):
        assert (
            map_geometry(None, db, cfg.replace(register=dataclasses.replace(cfg.register, enabled=True)))
            is None
        )
    assert "is not at hand" in caplog.text
