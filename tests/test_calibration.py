"""Every method's decision threshold by one rule (evaluation.calibration,
``interkey calibrate-thresholds``): the same Top-1 precision as InterKey at tau^h."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from clihelp import run_cli_capture
from interkey.config import Config, load
from interkey.errors import InterkeyError
from interkey.evaluation.calibration import (
    Top1,
    calibrate,
    precision_at,
    threshold_at_precision,
    wilson_upper,
)

# The worked example of docs/evaluation.md: curve points (t, precision) = (10, 1), (20, 2/3),
# (30, 3/4), (40, 3/5).
EXAMPLE = Top1(
    distance=np.array([10.0, 20.0, 20.0, 30.0, 40.0, np.nan]),
    true=np.array([True, False, True, True, False, False]),
)


def test_precision_at_a_threshold():
    assert precision_at(EXAMPLE, 20) == pytest.approx(2 / 3)
    assert precision_at(EXAMPLE, 29) == pytest.approx(2 / 3)
    assert precision_at(EXAMPLE, 100) == pytest.approx(3 / 5)
    assert math.isnan(precision_at(EXAMPLE, 5))


@pytest.mark.parametrize(("target", "expected"), [(1.0, 10), (0.8, 10), (0.7, 30), (0.6, 40), (0.5, 40)])
def test_threshold_is_the_largest_distance_still_that_precise(target, expected):
    # Precision is not monotonic (2/3 at 20, 3/4 at 30): the largest threshold that reaches the
    # target accepts the most matches at that precision. z = 0: the point rule.
    assert threshold_at_precision(EXAMPLE, target, z=0.0) == expected


def test_no_threshold_reaches_an_impossible_target():
    never = Top1(distance=np.array([3.0, 4.0]), true=np.array([False, False]))
    assert threshold_at_precision(never, 0.5, z=0.0) is None
    # 0 of 1 is not significantly below 0.5, but a curve that never reaches the target gets none.
    assert threshold_at_precision(never, 0.5) is None


def test_wilson_upper_bound_known_values():
    # 50 of 100 at 95 % two-sided (z = 1.96): the textbook interval 0.4038 .. 0.5962.
    assert float(wilson_upper(0.5, 100, 1.96)) == pytest.approx(0.5962, abs=1e-4)
    # 0 of 10 at z = 1.645: z^2 / (n + z^2).
    assert float(wilson_upper(0.0, 10, 1.645)) == pytest.approx(1.645**2 / (10 + 1.645**2))
    assert float(wilson_upper(0.7, 30, 0.0)) == pytest.approx(0.7)
    assert float(wilson_upper(1.0, 3, 1.645)) == 1.0


def _curve_with_precision(levels: list[tuple[int, float]]) -> Top1:
    """Top-1 matches at distances 0, 1, 2, ... whose cumulative precision follows ``levels``
    ((up to n, precision) pieces) as closely as whole counts allow (never rising above it)."""
    n_total = levels[-1][0]
    true_count = np.zeros(n_total + 1, int)
    for n in range(1, n_total + 1):
        level = next(p for upto, p in levels if n <= upto)
        true_count[n] = max(true_count[n - 1], min(int(level * n), true_count[n - 1] + 1))
    return Top1(distance=np.arange(float(n_total)), true=np.diff(true_count).astype(bool))


def test_a_flat_precision_curve_does_not_swing_the_threshold():
    # Precision 0.72 over the closest 100 matches, 0.66 up to 400, then falling to 0.40. For a
    # target of 0.68 the point rule stops a few matches past the first 100; 0.66 over 400
    # (standard error 0.024) is not significantly below the target, what follows is.
    flat = _curve_with_precision([(100, 0.72), (400, 0.66), (700, 0.40)])
    assert precision_at(flat, 99) == pytest.approx(0.72)
    assert precision_at(flat, 399) == pytest.approx(0.66)
    assert 100 <= threshold_at_precision(flat, 0.68, z=0.0) < 110
    tolerant = threshold_at_precision(flat, 0.68)
    assert 400 <= tolerant < 450
    assert float(wilson_upper(precision_at(flat, tolerant), tolerant + 1, 1.645)) >= 0.68
    after = tolerant + 1
    assert float(wilson_upper(precision_at(flat, after), after + 1, 1.645)) < 0.68


def test_calibrate_anchors_on_interkey_and_scales_the_baselines():
    # InterKey accepts 4 matches at tau^h = 50, 3 of them true: the target is 0.75. Scan Context's
    # distances are larger; it keeps precision >= 0.75 up to 130 bits (3 true of 4).
    interkey = Top1(np.array([20.0, 30.0, 40.0, 50.0, 60.0]), np.array([True, True, False, True, True]))
    sc = Top1(np.array([80.0, 100.0, 120.0, 130.0, 150.0]), np.array([True, True, True, False, False]))
    target, found = calibrate({"interkey": interkey, "scan-context": sc}, Config(), z=0.0)
    assert target == pytest.approx(0.75)
    assert found["interkey"].threshold == 50 and found["interkey"].bits == 288
    assert found["scan-context"].threshold == 130 and found["scan-context"].bits == 480
    assert found["scan-context"].precision == 0.75 and found["scan-context"].recall == 1.0
    assert found["scan-context"].accepted == pytest.approx(0.8)
    _, strict = calibrate({"interkey": interkey, "scan-context": sc}, Config(), target=0.8, z=0.0)
    assert strict["scan-context"].threshold == 120 and strict["scan-context"].precision == 1.0
    with pytest.raises(InterkeyError, match="InterKey"):
        calibrate({"scan-context": sc}, Config(), z=0.0)


def test_calibrate_thresholds_command_writes_a_config_override(tmp_path, capsys):
    out = tmp_path / "thresholds.yaml"
    args = ["calibrate-thresholds", "--drives", "1", "--length", "300", "--seed", "7", "--workers", "1"]
    args += ["-o", out]
    code, stdout, err = run_cli_capture(args, capsys)
    assert code == 0, err
    assert "target Top-1 precision" in stdout and "(InterKey at tau^h = 50)" in stdout
    assert "Wilson upper bound at z = 1.645" in " ".join(stdout.split())  # the console wraps lines
    rows = {
        line.split()[0]: line.split()
        for line in stdout.splitlines()
        if line.split()[:1] in (["interkey"], ["brisk"], ["scan-context"])
    }
    assert rows["interkey"][1] == "50" and rows["interkey"][2] == "288"
    written = yaml.safe_load(out.read_text())
    cfg = load(out)  # a valid --config file
    for method, key in (("scan-context", "scan_context_threshold"), ("brisk", "brisk_threshold")):
        if rows[method][1] != "none":
            assert written["match"][key] == int(rows[method][1]) == getattr(cfg.match, key)
