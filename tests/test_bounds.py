"""Bounds on what a request asks for, refused before anything is allocated (issue 37, item 3):
pixels per imprint, route length, region size, workers, the scheduler's address, and the YAML
config's size before parsing and its text after alias expansion (interkey.bounds, interkey.config)."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from clihelp import run_cli_capture
from interkey import bounds
from interkey.config import MAX_IMPRINT_PIXELS, YAML_MAX_EXPANDED_CHARS, Config, ImageConfig, load, safe_yaml
from interkey.errors import ConfigError, InterkeyError


def test_pixels_per_imprint_are_bounded_whatever_the_keys_allow_one_by_one() -> None:
    with pytest.raises(ConfigError, match=r"100000 x 100000 = 1e\+10 pixels per imprint, above the bound"):
        Config(image=ImageConfig(size_m=1000.0, resolution=0.01))
    # The default and the largest size at the default resolution (6250 x 6250) pass.
    assert Config().image.pixels == 750
    assert Config(image=ImageConfig(size_m=1000.0)).image.pixels == 6250


@settings(max_examples=60, deadline=None, derandomize=True)
@given(size=st.floats(10.0, 1000.0), resolution=st.floats(0.01, 5.0))
def test_property_an_accepted_imprint_fits_the_bound(size: float, resolution: float) -> None:
    """Every configuration that is built has at most MAX_IMPRINT_PIXELS pixels per imprint; every
    refusal names both keys."""
    try:
        cfg = Config(image=ImageConfig(size_m=size, resolution=resolution))
    except ConfigError as exc:
        assert "'image.size_m' / 'image.resolution'" in str(exc) or "outer_radius_m" in str(exc)
        return
    assert cfg.image.pixels**2 <= MAX_IMPRINT_PIXELS


def test_the_pixel_bound_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "c.yaml"
    path.write_text("image: {size_m: 1000, resolution: 0.01}\n")
    with pytest.raises(ConfigError, match=r"^.*c\.yaml: 'image\.size_m' / 'image\.resolution'"):
        load(path)


def test_yaml_whose_aliases_expand_to_too_much_text_is_refused_quickly() -> None:
    """127 kB-class YAML under the value budget (7000 aliases) that would build 880 MB of strings."""
    text = f"a: &a {'x' * 126_000}\nmatch: [" + ",".join(["*a"] * 7000) + "]\n"
    assert len(text) < 150_000
    start = time.perf_counter()
    with pytest.raises(ConfigError, match=f"more than {YAML_MAX_EXPANDED_CHARS} characters of text"):
        safe_yaml(text, source="t.yaml")
    assert time.perf_counter() - start < 30  # seconds, not the minutes of building 880 MB


def test_aliases_within_the_text_budget_still_load() -> None:
    text = "a: &a xyz\nb: [" + ",".join(["*a"] * 100) + "]\n"
    assert safe_yaml(text, source="t.yaml")["b"] == ["xyz"] * 100


def test_a_config_file_beyond_a_megabyte_is_refused_before_parsing(tmp_path: Path) -> None:
    path = tmp_path / "big.yaml"
    path.write_text("match:\n" + "- 1\n" * 300_000)  # 1.2 MB of a valid YAML list
    with pytest.raises(ConfigError, match=r"big\.yaml: refused: a config file of more than 1000000 bytes"):
        load(path)


def test_a_key_given_twice_is_refused_naming_both_lines() -> None:
    with pytest.raises(ConfigError, match=r"gives the key 'match' twice \(lines 1 and 3\)"):
        safe_yaml("match: {ratio: 1}\nimage: {}\nmatch: {top_n: 3}\n", source="d.yaml")
    with pytest.raises(ConfigError, match="gives the key 'ratio' twice"):
        safe_yaml("match:\n  ratio: 1\n  ratio: 2\n", source="d.yaml")
    # A merge key is not a repeated key.
    assert safe_yaml("a: &x {b: 1}\nc:\n  <<: *x\n  d: 2\n", source="m.yaml")["c"] == {"b": 1, "d": 2}


@pytest.mark.parametrize("length", [float("inf"), float("nan"), 1e9, 0.0, -5.0, bounds.MAX_ROUTE_M + 1])
def test_route_lengths_beyond_the_bound_are_refused(length: float) -> None:
    with pytest.raises(InterkeyError, match=r"--length: .* is not a drive length within"):
        bounds.check_route_length(length)


def test_the_library_bounds_a_random_route_too() -> None:
    from interkey.config import SimConfig
    from interkey.datasets.sim import SimulatedSequence

    with pytest.raises(InterkeyError, match="route length: inf m"):
        SimulatedSequence.random(None, float("inf"), SimConfig())  # type: ignore[arg-type]


def test_regions_and_workers_are_bounded() -> None:
    from interkey.sim.region import parse_tiles

    assert parse_tiles("100x100") == (100, 100)
    with pytest.raises(InterkeyError, match="100000x100000 = 10000000000 towns"):
        parse_tiles("100000x100000")
    cores = bounds.cpu_cores()
    assert bounds.check_workers(bounds.WORKERS_PER_CORE * cores) == bounds.WORKERS_PER_CORE * cores
    with pytest.raises(InterkeyError, match=f"more than 4 x the {cores} CPU core"):
        bounds.check_workers(10_000)


@pytest.mark.parametrize(
    "address", ["garbage", "", "tcp://head", "tcp://head:0", "tcp://head:99999", "foo://x:1", "tcp://a b:1"]
)
def test_scheduler_addresses_are_checked_before_anything(address: str) -> None:
    with pytest.raises(InterkeyError, match="is not a scheduler address such as tcp://head:8786"):
        bounds.check_scheduler_address(address)


@pytest.mark.parametrize("address", ["tcp://head:8786", "tls://10.0.0.1:8786", "tcp://[::1]:8786"])
def test_real_scheduler_addresses_pass(address: str) -> None:
    assert bounds.check_scheduler_address(address) == address


def test_an_unreachable_scheduler_is_one_line() -> None:
    from interkey.cluster import cluster_client

    with (
        pytest.raises(InterkeyError, match=r"--scheduler tcp://127\.0\.0\.1:1: cannot connect"),
        cluster_client(1, scheduler="tcp://127.0.0.1:1"),
    ):
        pass


@pytest.mark.parametrize(
    "args, says",
    [
        (["sim", "MAP", "-o", "OUT", "--length", "inf"], "--length: inf m"),
        (["town", "--tiles", "100000x100000", "-o", "OUT"], "--tiles: 100000x100000"),
        (["build-db", "MAP", "-o", "OUT", "--workers", "10000"], "--workers: 10000 worker processes"),
        (["build-db", "MAP", "-o", "OUT", "--scheduler", "garbage"], "--scheduler: 'garbage'"),
        (["calibrate-thresholds", "--workers", "10000"], "--workers: 10000 worker processes"),
        (["benchmark", "--workers", "10000", "--out", "OUT"], "--workers: 10000 worker processes"),
    ],
)
def test_the_commands_refuse_in_one_line_before_work(
    args: list[str], says: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from synthetic import write_tiny_map

    roads, _, _ = write_tiny_map(tmp_path)
    subst = {"MAP": str(roads), "OUT": str(tmp_path / "out")}
    code, _, err = run_cli_capture([subst.get(a, a) for a in args], capsys)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error: ") and says in lines[0], err
    assert not (tmp_path / "out").exists()
