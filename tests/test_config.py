"""Configuration: the paper's Table II defaults, YAML overrides, and refusals that name the key."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml

from clihelp import run_cli, run_cli_capture
from interkey import config as cfgmod
from interkey.config import Config
from interkey.errors import ConfigError


def test_defaults_are_table_ii() -> None:
    c = Config()
    assert (c.image.size_m, c.image.resolution, c.image.pixels) == (120.0, 0.16, 750)
    assert (c.keyframes.window, c.keyframes.distance_m, c.keyframes.heading_deg) == (21, 5.0, 10.0)
    assert c.keyframes.heading_rad == pytest.approx(math.radians(10.0))
    d = c.describe
    assert (d.outer_radius_m, d.inner_radius_m, d.symmetry_threshold, d.rings, d.base_cells) == (
        40.0,
        10.0,
        0.1,
        8,
        8,
    )
    assert c.match.threshold == 50
    assert c.roads.preset == "drive"


def test_partial_override_keeps_other_defaults(tmp_path: Path) -> None:
    p = tmp_path / "c.yaml"
    p.write_text("match:\n  threshold: 40\nkeyframes:\n  window: 11\n")
    c = cfgmod.load(p)
    assert c.match.threshold == 40
    assert c.keyframes.window == 11
    assert c.match.top_n == Config().match.top_n
    assert c.describe == Config().describe


def test_dump_round_trips() -> None:
    text = cfgmod.dump_yaml(Config())
    assert cfgmod.from_dict(yaml.safe_load(text)) == Config()


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("match:\n  treshold: 3\n", "match.treshold"),
        ("images:\n  size_m: 3\n", "images"),
        ("image:\n  resolution: -1\n", "image.resolution"),
        ("keyframes:\n  window: 2.5\n", "keyframes.window"),
        ("keyframes:\n  window: 20\n", "keyframes.window"),
        ("roads:\n  preset: motorways\n", "roads.preset"),
        ("describe:\n  inner_radius_m: 50\n", "describe.inner_radius_m"),
        ("describe:\n  map_line_reach_m: 10.5\n", "describe.map_line_reach_m"),
    ],
)
def test_bad_values_name_the_key(tmp_path: Path, text: str, key: str) -> None:
    p = tmp_path / "c.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=rf"'{key}'|{key}"):
        cfgmod.load(p)


def test_cli_config_dump_and_refusal(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert run_cli(["config", "dump"]) == 0
    assert yaml.safe_load(capsys.readouterr().out)["describe"]["rings"] == 8
    bad = tmp_path / "bad.yaml"
    bad.write_text("match: {nope: 1}\n")
    assert run_cli(["config", "dump", "--config", bad]) == 2
    err = capsys.readouterr().err
    assert "match.nope" in err and str(bad) in err
    assert "Traceback" not in err
    assert run_cli(["config", "dump", "--config", tmp_path / "missing.yaml"]) == 2


@pytest.mark.parametrize(
    ("build", "yaml_text"),
    [
        (lambda: cfgmod.MatchConfig(ratio=7.0), "match:\n  ratio: 7.0\n"),
        (lambda: cfgmod.MatchConfig(top_n="ten"), "match:\n  top_n: ten\n"),
        (lambda: cfgmod.RoadsConfig(preset="motorways"), "roads:\n  preset: motorways\n"),
        (lambda: cfgmod.LocalizeConfig(causal=1), "localize:\n  causal: 1\n"),
        (lambda: Config(keyframes=cfgmod.KeyframeConfig(window=20)), "keyframes:\n  window: 20\n"),
    ],
)
def test_configs_built_in_code_are_refused_like_yaml(build, yaml_text: str, tmp_path: Path) -> None:
    p = tmp_path / "c.yaml"
    p.write_text(yaml_text)
    with pytest.raises(ConfigError) as from_file:
        cfgmod.load(p)
    with pytest.raises(ConfigError) as in_code:
        build()
    # One validation path: the same message, less the file name.
    assert str(from_file.value) == f"{p}: {in_code.value}"


def test_sections_built_in_code_are_coerced_like_yaml() -> None:
    lidar = cfgmod.LidarConfig(road_labels=[40, 44], max_range_m=50)
    assert lidar.road_labels == (40, 44) and isinstance(lidar.max_range_m, float)
    assert Config(lidar=lidar) == cfgmod.from_dict({"lidar": {"road_labels": [40, 44], "max_range_m": 50}})
    with pytest.raises(ConfigError, match="'match' must be a MatchConfig"):
        Config(match=3)  # type: ignore[arg-type]


def test_paper_mode_sets_every_addition_back_and_keeps_the_rest() -> None:
    base = Config().replace(sim=cfgmod.SimConfig(seed=7))
    p = cfgmod.paper_mode(base)
    assert p.roads.preset == "paper" and Config().roads.preset == "drive"
    lidar = p.lidar
    assert (lidar.junction_radius_m, lidar.refine_outer_m, lidar.building_min_keyframes) == (None, None, 1)
    assert (p.lidar.spur_length_m, p.lidar.hole_area_m2, p.lidar.fill_footprint) == (0.0, 0.0, False)
    assert p.describe.map_orientations == p.match.query_orientations == "characteristic"
    assert (p.match.yaw_search_deg, p.match.ratio, p.localize.min_agreeing) == (0.0, None, 1)
    assert p.register.enabled is False
    # Everything outside PAPER_MODE is the caller's: the paper's tau^h, the seed, Table II.
    assert (p.match.threshold, p.sim.seed, p.image.pixels) == (50, 7, 750)
    for section, kv in cfgmod.PAPER_MODE.items():
        for key, value in kv.items():
            default = getattr(getattr(Config(), section), key)
            assert default != value, f"{section}.{key} is already the paper's"


def test_config_dump_paper_round_trips_and_wins_over_the_config_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    over = tmp_path / "c.yaml"
    over.write_text("register:\n  enabled: true\n  lost_after: 5\n")
    code, out, err = run_cli_capture(["config", "dump", "--paper", "--config", str(over)], capsys)
    assert code == 0, err
    got = cfgmod.from_dict(yaml.safe_load(out))
    assert got.register.enabled is False and got.register.lost_after == 5
    assert got == cfgmod.paper_mode(cfgmod.load(over))
