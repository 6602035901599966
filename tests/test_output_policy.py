"""Issue 37, item 1: one output-path policy for every command that writes (``interkey.fileio``).

A folder is replaced only when its marker's *content* says it is an earlier output of the same
command and it holds no file that output did not write (unless ``--force``); no output holds an
input or lies inside one; ``-o FILE`` replaces only a file of its own kind; devices, FIFOs, links
to anything but a file or folder, ``/`` and the home folder are refused. Every refusal is one line
``error: PATH: ...`` and exit 2, with nothing changed."""

from __future__ import annotations

import json
import os
import string
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from clihelp import run_cli_capture
from interkey.errors import InputFileError
from interkey.fileio import LEGACY_MARKER_KEYS, OWNER_KEY, atomic_dir, claim_output, read_owner
from synthetic import write_tiny_map


@pytest.fixture(scope="module")
def tiny_db(tmp_path_factory) -> Path:
    """A real database of the tiny map (for ``db export``, the cheap real command)."""
    from clihelp import run_cli

    folder = tmp_path_factory.mktemp("db")
    roads, _, _ = write_tiny_map(folder)
    db = folder / "tiny.ikdb"
    assert run_cli(["build-db", roads, "-o", db]) == 0
    return db


def _one_error(err: str, *parts: str) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    for part in parts:
        assert part in lines[0], err


def _snapshot(root: Path) -> dict[str, bytes]:
    return {
        p.relative_to(root).as_posix(): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and not p.is_symlink()
    }


def _earlier_run(out: Path, **files: str) -> Path:
    """A genuine run folder (its marker written by this interkey) holding ``files``."""
    with atomic_dir(out, marker="run.json") as tmp:
        (tmp / "run.json").write_text(json.dumps({"sequence": "00", "frames": 1}))
        for name, text in files.items():
            (tmp / name).write_text(text)
    return out


def _localize(out: Path, db: Path, *extra: object) -> list[object]:
    return ["localize", "--db", db, "--sequence", out.parent / "no-sequence", "-o", out, *extra]


# ---------------------------------------------------------------------------------------------
# 1. a user's file named run.json does not make a folder ours
# ---------------------------------------------------------------------------------------------


def test_a_users_run_json_does_not_make_the_folder_replaceable(tmp_path: Path, capsys) -> None:
    user = tmp_path / "mine"
    user.mkdir()
    (user / "run.json").write_text('{"my": "training log"}')
    (user / "thesis.tex").write_text("precious")
    before = _snapshot(tmp_path)
    code, _, err = run_cli_capture(_localize(user, tmp_path / "none.ikdb"), capsys)
    assert code == 2
    _one_error(err, str(user), "run.json that interkey did not write")
    with pytest.raises(InputFileError, match="did not write"), atomic_dir(user, marker="run.json"):
        pass
    assert _snapshot(tmp_path) == before


def test_markers_are_written_with_kind_version_and_id_and_old_ones_stay_readable(tmp_path: Path) -> None:
    out = _earlier_run(tmp_path / "run", **{"poses.txt": "1 0 0"})
    owner = json.loads((out / "run.json").read_text())[OWNER_KEY]
    assert owner["kind"] == "run.json" and len(owner["id"]) == 32 and owner["interkey_version"]
    assert owner["files"] == ["poses.txt", "run.json"]
    assert json.loads((out / "run.json").read_text())["sequence"] == "00"  # the caller's keys kept
    # Markers of interkey before the ownership record: a run's meta, the small default marker.
    legacy = tmp_path / "legacy"
    legacy.mkdir()
    (legacy / "run.json").write_text(json.dumps({k: 1 for k in LEGACY_MARKER_KEYS["run.json"]}))
    (legacy / "poses.txt").write_text("old")
    assert read_owner(legacy / "run.json", "run.json") == {"files": None}
    with atomic_dir(legacy, marker="run.json") as tmp:
        (tmp / "run.json").write_text("{}")
    report = tmp_path / "report"
    report.mkdir()
    (report / "interkey_report.json").write_text('{"written_by": "interkey", "interkey_version": "0.1"}')
    with atomic_dir(report, marker="interkey_report.json"):
        pass
    # A copied marker of another kind is not this kind's.
    (report / "x.json").write_text((out / "run.json").read_text())
    assert read_owner(report / "x.json", "interkey_report.json") is None


# ---------------------------------------------------------------------------------------------
# 2. an output that holds an input, or lies inside one
# ---------------------------------------------------------------------------------------------


def test_an_output_holding_an_input_is_refused(tmp_path: Path, capsys) -> None:
    run = _earlier_run(tmp_path / "run", **{"town.ikdb": "the only copy"})
    before = _snapshot(tmp_path)
    code, _, err = run_cli_capture(_localize(run, run / "town.ikdb"), capsys)
    assert code == 2
    _one_error(err, str(run), "holds an input of this command", "town.ikdb")
    # Through a link too (resolved paths): the link's target holds the input.
    link = tmp_path / "link"
    link.symlink_to(run)
    with (
        pytest.raises(InputFileError, match="holds an input"),
        claim_output(link, marker="run.json", inputs=[run / "town.ikdb"]),
    ):
        pass
    assert _snapshot(tmp_path) == before


def test_an_output_inside_an_input_is_refused(tmp_path: Path, capsys) -> None:
    run = _earlier_run(tmp_path / "run", **{"config.yaml": "a: 1"})
    before = _snapshot(tmp_path)
    code, _, err = run_cli_capture(["evaluate", run, "--sequence", tmp_path, "-o", run / "report"], capsys)
    assert code == 2
    _one_error(err, str(run / "report"), "lies inside an input of this command")
    assert _snapshot(tmp_path) == before and not (run / "report").exists()


# ---------------------------------------------------------------------------------------------
# 3. -o FILE replaces only a file of its kind
# ---------------------------------------------------------------------------------------------


def test_build_db_replaces_only_a_database_file(tmp_path: Path, capsys) -> None:
    roads, _, _ = write_tiny_map(tmp_path)
    notes = tmp_path / "notes.txt"
    notes.write_text("my notes")
    code, _, err = run_cli_capture(["build-db", roads, "-o", notes], capsys)
    assert code == 2
    _one_error(err, str(notes), "exists and is not an interkey database")
    assert notes.read_text() == "my notes"
    old_db = tmp_path / "old.ikdb"
    old_db.write_bytes(b"IKARRAY\x02" + b"\0" * 64)  # a database's magic: replaced
    code, _, err = run_cli_capture(["build-db", roads, "-o", old_db], capsys)
    assert code == 0, err
    assert old_db.stat().st_size > 72


def test_db_export_replaces_only_a_geojson_file(tiny_db: Path, tmp_path: Path, capsys) -> None:
    notes = tmp_path / "notes.geojson"
    notes.write_text("not GeoJSON, my notes")
    code, _, err = run_cli_capture(["db", "export", tiny_db, "--geojson", notes], capsys)
    assert code == 2
    _one_error(err, str(notes), "exists and is not a GeoJSON file")
    assert notes.read_text() == "not GeoJSON, my notes"
    earlier = tmp_path / "keypoints.geojson"
    assert run_cli_capture(["db", "export", tiny_db, "--geojson", earlier], capsys)[0] == 0
    assert run_cli_capture(["db", "export", tiny_db, "--geojson", earlier], capsys)[0] == 0


# ---------------------------------------------------------------------------------------------
# 4. devices, FIFOs, odd links, / and the home folder
# ---------------------------------------------------------------------------------------------


def test_a_fifo_a_device_and_odd_links_are_refused_as_file_outputs(
    tiny_db: Path, tmp_path: Path, capsys
) -> None:
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    to_fifo = tmp_path / "to_pipe"
    to_fifo.symlink_to(fifo)
    dangling = tmp_path / "dangling"
    dangling.symlink_to(tmp_path / "nowhere")
    cases = [
        (fifo, "is a FIFO, not a regular file"),
        (Path("/dev/null"), "is a device, not a regular file"),
        (to_fifo, "is a link to a FIFO, not a file"),
        (dangling, "is a dangling link, not a file"),
        (tmp_path, "is a folder, not a regular file"),
    ]
    for out, problem in cases:
        code, _, err = run_cli_capture(["db", "export", tiny_db, "-o", out], capsys)
        assert code == 2, out
        _one_error(err, f"{out}: {problem}")
    assert fifo.is_fifo() and to_fifo.is_symlink() and dangling.is_symlink()


def test_root_home_and_a_link_to_a_file_are_refused_as_folders(
    tmp_path: Path, capsys, monkeypatch: pytest.MonkeyPatch
) -> None:
    code, _, err = run_cli_capture(_localize(Path("/"), tmp_path / "x.ikdb"), capsys)
    assert code == 2
    _one_error(err, "/: is the root folder")
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    code, _, err = run_cli_capture(_localize(home, tmp_path / "x.ikdb"), capsys)
    assert code == 2
    _one_error(err, f"{home}: is the home folder")
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    link = tmp_path / "link"
    link.symlink_to(fifo)
    for out, problem in ((fifo, "is a FIFO, not a folder"), (link, "is a link to a FIFO, not a folder")):
        code, _, err = run_cli_capture(_localize(out, tmp_path / "x.ikdb"), capsys)
        assert code == 2
        _one_error(err, f"{out}: {problem}")
    assert fifo.is_fifo() and link.is_symlink()


# ---------------------------------------------------------------------------------------------
# 5. files a user added to an earlier output
# ---------------------------------------------------------------------------------------------


def test_files_added_to_an_earlier_run_are_named_and_kept_unless_force(tmp_path: Path, capsys) -> None:
    run = _earlier_run(tmp_path / "run", **{"poses.txt": "1 0 0"})
    (run / "my_notes.md").write_text("what I saw")
    (run / "plots").mkdir()
    (run / "plots" / "mine.png").write_bytes(b"png")
    before = _snapshot(tmp_path)
    code, _, err = run_cli_capture(_localize(run, tmp_path / "none.ikdb"), capsys)
    assert code == 2
    _one_error(err, str(run), "holds files interkey did not write (my_notes.md, plots/mine.png)", "--force")
    assert _snapshot(tmp_path) == before
    # --force passes the folder's check (this run then fails on its missing database, not on OUT).
    code, _, err = run_cli_capture(_localize(run, tmp_path / "none.ikdb", "--force"), capsys)
    assert code == 2 and "none.ikdb" in err and "did not write" not in err
    with atomic_dir(run, marker="run.json", force=True) as tmp:
        (tmp / "run.json").write_text("{}")
    assert sorted(p.name for p in run.iterdir()) == ["run.json"]


# ---------------------------------------------------------------------------------------------
# The property: whatever the tree, the inputs and the marker, no user file changes
# ---------------------------------------------------------------------------------------------

NAMES = st.text(string.ascii_lowercase + "._", min_size=1, max_size=6).filter(lambda s: s not in (".", ".."))
TREE = st.dictionaries(
    st.lists(NAMES, min_size=1, max_size=3).map(lambda parts: "/".join(parts)),
    st.binary(max_size=40),
    max_size=6,
)
MARKERS = st.one_of(
    st.binary(max_size=60),
    st.recursive(
        st.none() | st.booleans() | st.integers() | st.text(max_size=8),
        lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
        max_leaves=8,
    ).map(lambda v: json.dumps(v).encode()),
    st.fixed_dictionaries(
        {
            OWNER_KEY: st.fixed_dictionaries(
                {
                    "kind": st.sampled_from(["run.json", "interkey_report.json", 3]),
                    "id": st.sampled_from(["0" * 31, "x", 5]),
                    "files": st.just([]),
                }
            )
        }
    ).map(lambda v: json.dumps(v).encode()),
)
STATES = st.sampled_from(["absent", "user", "marker", "earlier"])
INPUT_PLACES = st.lists(st.sampled_from(["inside", "same", "parent", "sibling", "deep"]), max_size=3)


def _write_tree(root: Path, tree: dict[str, bytes]) -> None:
    for rel, data in tree.items():
        p = root / rel
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_bytes(data)
        except (FileExistsError, NotADirectoryError, IsADirectoryError):
            continue  # a name that is both a file and a folder of the tree: the first one wins


def _inputs(base: Path, out: Path, places: list[str]) -> list[Path]:
    where = {
        "inside": out / "town.ikdb",
        "same": out,
        "parent": base,
        "sibling": base / "sibling.osm",
        "deep": out / "a" / "b" / "config.yaml",
    }
    return [where[p] for p in places]


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(state=STATES, tree=TREE, around=TREE, marker=MARKERS, places=INPUT_PLACES, force=st.booleans())
def test_property_no_user_file_ever_changes(state, tree, around, marker, places, force) -> None:
    with tempfile.TemporaryDirectory() as tmp_name:
        base = Path(tmp_name)
        out = base / "out"
        if state == "earlier":
            _earlier_run(out, **{"poses.txt": "ours"})
        elif state in ("user", "marker"):
            out.mkdir()
        if state == "marker":
            (out / "run.json").write_bytes(marker)
        if state != "absent":
            _write_tree(out, tree)
        _write_tree(base / "around", around)
        for p in _inputs(base, out, places):
            if p != base and p.parent.is_dir() and not p.exists():
                p.write_bytes(b"an input")
        ours = _snapshot(out) if state == "earlier" else {}
        user_files = {k: v for k, v in _snapshot(base).items() if k.removeprefix("out/") not in ours}
        removable = force and state == "earlier"
        try:
            with atomic_dir(out, marker="run.json", inputs=_inputs(base, out, places), force=force) as new:
                (new / "new.txt").write_text("new")
            replaced = True
        except InputFileError:
            replaced = False
        after = _snapshot(base)
        for rel, data in user_files.items():
            if removable and rel.startswith("out/") and replaced:
                continue  # --force: the user asked for the earlier output to go, their files with it
            assert after.get(rel) == data, rel
        if replaced:
            assert (out / "new.txt").read_text() == "new"


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(tree=TREE, target=st.integers(min_value=0, max_value=20))
def test_property_db_export_never_changes_a_user_file(tiny_db: Path, tree, target) -> None:
    """The real command: ``db export DB -o P`` with P a user's file, a user's folder, the
    database or a new path; afterwards every file that was there is byte-identical."""
    from clihelp import run_cli

    with tempfile.TemporaryDirectory() as tmp_name:
        base = Path(tmp_name)
        _write_tree(base, tree)
        db = base / "db.ikdb"
        db.write_bytes(tiny_db.read_bytes())
        candidates = [*sorted(base.rglob("*")), base / "new.geojson"]
        out = candidates[target % len(candidates)]
        before = _snapshot(base)
        code = run_cli(["db", "export", db, "-o", out])
        after = _snapshot(base)
        assert code in (0, 2)
        for rel, data in before.items():
            assert after.get(rel) == data, (rel, out)
        if code == 0:
            assert out.relative_to(base).as_posix() not in before
