"""Where the paper mode loses its queries (issue 35): a waterfall of InterKey's stages on the
KITTI-on-OSM benchmark, for the paper mode, the defaults, and the paper mode with each addition
to the paper switched on alone (forward selection).

    .venv/bin/python -m benchmarks.waterfall [--sequences 07] [--seeds 0] [--workers 2]
        [--only TEXT ...] [--json FILE]

Stages, per (sequence, seed) and variant, each counted from the benchmark's own evaluation of the
run (:func:`interkey.evaluation.accuracy.benchmark_job`, whose
:class:`~interkey.evaluation.evaluate.SequenceEvaluation` holds the metrics of
:mod:`interkey.evaluation.metrics`; nothing is re-computed here):

1. ``windows`` -- keyframe windows processed;
2. ``detected`` -- windows in which a junction was detected;
3. ``queries`` -- detected windows that were described and matched (Recall@TopN's denominator);
4. ``near`` -- queries within 5 m of a map keypoint (the only ones that can be true at all);
5. ``near_top10`` / ``near_top1`` -- near queries with a true candidate among the first 10 / at
   rank 1;
6. ``accepted`` -- queries whose best candidate passed the decision (``accepted_true``: and is
   true);
7. ``recall_5m`` -- Recall@5 m over all frames (eq. 10).

``windows >= detected >= queries >= near >= near_top10 >= near_top1 >= accepted_true`` and
``accepted_true <= accepted <= queries`` (:func:`violations`).

The variants: ``paper`` (:func:`interkey.config.paper_mode`), then one per key of
:data:`interkey.config.PAPER_MODE` (the paper mode with that one key at its default value; its
name is the addition's in ``docs/additions.md`` via ``benchmarks.sensitivity.ADDITIONS``), then
``defaults``. Simulated LiDAR along the real KITTI poses over the real OSM maps, the default
(calibrated) world seeded by each ``--seeds`` value, InterKey only. Prints one Markdown table per
sequence and seed, and a table of each stage's share of the stage before (paper, defaults); with
``--json`` writes every row.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import itertools
import math
import shlex
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from interkey import config as cfgmod
from interkey.config import Config
from interkey.evaluation import accuracy as bm
from interkey.evaluation import metrics, report
from interkey.evaluation.evaluate import SequenceEvaluation
from interkey.evaluation.parallel import map_jobs

from .bench_sim import machine
from .sensitivity import ADDITIONS, DB_SECTIONS, REPO

METHOD = "interkey"
PAPER = "paper"
DEFAULTS = "defaults"
RADIUS_M = 5.0

CHAIN = ("windows", "detected", "queries", "near", "near_top10", "near_top1", "accepted_true")
"""The stages that can only shrink, in order."""

SHARES = (
    ("detected", "windows"),
    ("queries", "detected"),
    ("near", "queries"),
    ("near_top10", "near"),
    ("near_top1", "near"),
    ("accepted_true", "near_top1"),
)
"""Each stage's share of the one it is drawn from: (stage, of)."""


# ---------------------------------------------------------------------------------------------
# Rows: one run's evaluation -> its stage counts
# ---------------------------------------------------------------------------------------------


def _count(share: float, of: int) -> int:
    """The number of items that ``share`` (a fraction of ``of`` items) stands for; 0 when ``of``
    is 0 (the share is then NaN)."""
    if of <= 0 or not math.isfinite(share):
        return 0
    return round(share * of)


def _median(values: np.ndarray) -> float:
    return float(np.median(values)) if len(values) else math.nan


def _min(values: np.ndarray) -> float:
    return float(np.min(values)) if len(values) else math.nan


def waterfall_row(ev: SequenceEvaluation, radius_m: float = RADIUS_M) -> dict[str, Any]:
    """The stage counts of one method's run on one sequence, from its evaluation
    (:func:`interkey.evaluation.evaluate.evaluate_run`): the counts of the module docstring, the
    shares behind them (``near_share``, ``recall_near_top1`` / ``recall_near_top10`` over the near
    queries, ``recall_top1`` / ``recall_top10`` over all queries, fractions), the median and the
    smallest descriptor distance of the true Top-1 candidates (``true_top1_bits_median`` /
    ``_min``, Hamming bits; NaN without one: what tau^h is measured against), ``recall_<K>m`` for
    every K of the run, ``frames`` and ``localized`` (frames with an estimate)."""
    near = int(ev.queries_near)
    top1_true = ev.top1_true.astype(bool)
    accepted = ev.top1_accepted.astype(bool)
    row: dict[str, Any] = {
        "windows": int(ev.windows),
        "detected": int(ev.detected),
        "queries": int(ev.queries),
        "near": near,
        "near_top10": _count(float(ev.recall_topn_near[9]), near),
        "near_top1": _count(float(ev.recall_topn_near[0]), near),
        "accepted": int(accepted.sum()),
        "accepted_true": int((accepted & top1_true).sum()),
        "near_share": metrics.near_share(near, ev.queries),
        "recall_near_top1": float(ev.recall_topn_near[0]),
        "recall_near_top10": float(ev.recall_topn_near[9]),
        "recall_top1": float(ev.recall_topn[0]),
        "recall_top10": float(ev.recall_topn[9]),
        "true_top1_bits_median": _median(ev.top1_distance[top1_true]),
        "true_top1_bits_min": _min(ev.top1_distance[top1_true]),
        "frames": int(ev.frames),
        "localized": int(sum(1 for e in ev.errors if math.isfinite(e))),
    }
    for k, v in sorted(ev.recall_km.items()):
        row[metrics.recall_key(k)] = float(v)
    if radius_m not in ev.recall_km:
        row[metrics.recall_key(radius_m)] = math.nan
    return row


def violations(row: Mapping[str, Any]) -> list[str]:
    """The orderings of the stage counts that ``row`` breaks (empty when it is a waterfall)."""
    out = [f"{a} {row[a]} < {b} {row[b]}" for a, b in itertools.pairwise(CHAIN) if row[a] < row[b]]
    if row["accepted"] > row["queries"]:
        out.append(f"accepted {row['accepted']} > queries {row['queries']}")
    if row["accepted_true"] > row["accepted"]:
        out.append(f"accepted_true {row['accepted_true']} > accepted {row['accepted']}")
    return out


def stage_shares(row: Mapping[str, Any]) -> dict[str, float]:
    """Each stage's share of the one before (:data:`SHARES`), fractions (NaN where the one before
    is empty), and ``recall_5m``."""
    out = {f"{a}/{b}": (row[a] / row[b] if row[b] > 0 else math.nan) for a, b in SHARES}
    out["recall_5m"] = float(row.get(metrics.recall_key(RADIUS_M), math.nan))
    return out


def first_loss(paper: Mapping[str, Any], defaults: Mapping[str, Any]) -> tuple[str, float]:
    """The stage whose share of the stage before (:func:`stage_shares`) the paper mode keeps the
    least of, against the defaults: ``(stage, paper share / defaults share)``; the earliest such
    stage on a tie. NaN shares (an empty stage before) are skipped."""
    p, d = stage_shares(paper), stage_shares(defaults)
    best, ratio = "", math.inf
    for key in (f"{a}/{b}" for a, b in SHARES):
        if not (math.isfinite(p[key]) and math.isfinite(d[key])) or d[key] <= 0:
            continue
        r = p[key] / d[key]
        if r < ratio:
            best, ratio = key, r
    return best, ratio


# ---------------------------------------------------------------------------------------------
# Variants
# ---------------------------------------------------------------------------------------------


def addition_names() -> dict[tuple[str, str], str]:
    """(section, key) of :data:`~interkey.config.PAPER_MODE` -> the addition's name."""
    return {(s, k): name for name, o in ADDITIONS for s, kv in o.items() for k in kv}


def variants(base: Config | None = None) -> list[tuple[str, Config, dict[str, dict[str, Any]]]]:
    """``(name, config, overrides)``: the paper mode, the paper mode with each key of
    :data:`~interkey.config.PAPER_MODE` set back to its value in ``base`` (default: the
    defaults) alone, and ``base`` itself; ``overrides`` is what differs from the paper mode."""
    base = Config() if base is None else base
    paper = cfgmod.paper_mode(base)
    names = addition_names()
    out: list[tuple[str, Config, dict[str, dict[str, Any]]]] = [(PAPER, paper, {})]
    for section, kv in cfgmod.PAPER_MODE.items():
        for key in kv:
            value = getattr(getattr(base, section), key)
            change = {section: {key: value}}
            label = f"+ {names.get((section, key), key)} ({section}.{key})"
            out.append((label, cfgmod.with_overrides(paper, change), change))
    out.append((DEFAULTS, base, {}))
    return out


def selected(
    all_variants: Sequence[tuple[str, Config, dict[str, dict[str, Any]]]], only: Sequence[str] | None
) -> list[tuple[str, Config, dict[str, dict[str, Any]]]]:
    """The paper mode, the defaults and the variants whose name contains one of ``only`` (every
    variant when ``only`` is empty)."""
    if not only:
        return list(all_variants)
    keep = [v for v in all_variants if v[0] in (PAPER, DEFAULTS) or any(t in v[0] for t in only)]
    unknown = [t for t in only if not any(t in v[0] for v in all_variants)]
    if unknown:
        raise ValueError(f"no variant matches {unknown[0]!r}")
    return keep


# ---------------------------------------------------------------------------------------------
# Running
# ---------------------------------------------------------------------------------------------


def _job(
    job: tuple[str, str, int], *, bundles: dict[str, dict[str, bm.MapBundle]], configs: dict, data_dir: Path
) -> dict[str, Any]:
    """One (variant, sequence, seed): the benchmark's own job, InterKey's stage counts."""
    variant, sequence, seed = job
    start = time.perf_counter()
    cfg = configs[variant]
    runs = bm.benchmark_job((sequence, seed), bundles=bundles[variant], data_dir=data_dir, cfg=cfg)
    row = waterfall_row(runs[METHOD].evaluation, cfg.evaluation.true_match_m)
    row["wall_s"] = round(time.perf_counter() - start, 1)
    return row


def prepare_bundles(
    configs: Mapping[str, Config], maps: Mapping[str, Any]
) -> dict[str, dict[str, bm.MapBundle]]:
    """Per variant, per sequence, its map's InterKey database; one build per distinct setting of
    the sections that decide a database (``DB_SECTIONS``) and per map."""
    built: dict[str, dict[str, bm.MapBundle]] = {}
    out: dict[str, dict[str, bm.MapBundle]] = {}
    for name, cfg in configs.items():
        key = repr([getattr(cfg, s) for s in DB_SECTIONS])
        if key not in built:
            by_map: dict[str, bm.MapBundle] = {}
            built[key] = {}
            for s, data in maps.items():
                m = bm.SEQUENCE_MAP[s]
                if m not in by_map:
                    by_map[m] = bm.prepare_map(data, cfg, (METHOD,))
                built[key][s] = by_map[m]
        out[name] = built[key]
    return out


def run(
    sequences: Sequence[str],
    seeds: Sequence[int],
    *,
    data_dir: Path,
    workers: int = 1,
    only: Sequence[str] | None = None,
    log: Any = None,
) -> dict[str, Any]:
    """Every selected variant on every (sequence, seed): ``{"variants": {name: overrides},
    "rows": {"<seq>/<seed>": {name: row}}, "wall_s": ...}``."""
    say = log or (lambda msg: None)
    start = time.perf_counter()
    chosen = selected(variants(), only)
    configs = {name: cfg for name, cfg, _ in chosen}
    root = bm.check_data_dir(data_dir, sequences)
    maps = {s: bm.load_benchmark_map(root, s) for s in sequences}
    bundles = prepare_bundles(configs, maps)
    say(f"databases ready, {time.perf_counter() - start:.0f} s")
    jobs = [(name, s, seed) for s in sequences for seed in seeds for name in configs]
    say(f"{len(configs)} variants x {len(sequences)} sequences x {len(seeds)} seeds = {len(jobs)} jobs")
    done = map_jobs(
        _job, jobs, workers=workers,
        shared={"bundles": bundles, "configs": configs, "data_dir": root},
        progress=lambda d, t: say(f"  {d}/{t} jobs, {time.perf_counter() - start:.0f} s"),
    )  # fmt: skip
    rows: dict[str, dict[str, Any]] = {}
    for (name, s, seed), row in zip(jobs, done, strict=True):
        rows.setdefault(f"{s}/{seed}", {})[name] = row
    return {
        "variants": {name: change for name, _, change in chosen},
        "rows": rows,
        "wall_s": round(time.perf_counter() - start, 1),
    }


# ---------------------------------------------------------------------------------------------
# Tables
# ---------------------------------------------------------------------------------------------


def _of(n: int, whole: int) -> str:
    return f"{n} ({report.pct(n / whole)})" if whole > 0 else f"{n} (-)"


def _bits(r: Mapping[str, Any]) -> str:
    med, low = r.get("true_top1_bits_median"), r.get("true_top1_bits_min")
    if med is None or not math.isfinite(med):
        return report.MISSING
    return f"{med:g} ({low:g})"


HEADER = [
    "variant",
    "windows",
    "detected",
    "queries",
    "near (% of queries)",
    "near Top-10 (% of near)",
    "near Top-1 (% of near)",
    "accepted",
    "accepted true",
    "true Top-1 bits (median, min)",
    "Top-1 all (%)",
    "Recall@5 m (%)",
    "s",
]


def render(rows: Mapping[str, Mapping[str, Any]], *, title: str | None = None) -> str:
    """One (sequence, seed)'s rows as a Markdown table, in the order given."""
    cells = []
    for name, r in rows.items():
        cells.append([
            name, str(r["windows"]), str(r["detected"]), str(r["queries"]),
            _of(r["near"], r["queries"]), _of(r["near_top10"], r["near"]), _of(r["near_top1"], r["near"]),
            str(r["accepted"]), str(r["accepted_true"]), _bits(r), report.pct(r["recall_top1"]),
            report.pct(r.get(metrics.recall_key(RADIUS_M))), f"{r.get('wall_s', math.nan):.0f}",
        ])  # fmt: skip
    return report.render_table(HEADER, cells, align="l" + "r" * (len(HEADER) - 1), title=title)


def _ratio(a: float, b: float) -> str:
    return f"{a / b:.2f}" if math.isfinite(a) and math.isfinite(b) and b > 0 else report.MISSING


def render_shares(rows: Mapping[str, Mapping[str, Any]]) -> str:
    """Each stage's share of the one before, paper mode beside the defaults, and
    :func:`first_loss`."""
    p, d = stage_shares(rows[PAPER]), stage_shares(rows[DEFAULTS])
    cells = [[k, report.pct(p[k]), report.pct(d[k]), _ratio(p[k], d[k])] for k in p]
    stage, ratio = first_loss(rows[PAPER], rows[DEFAULTS])
    header = ["stage / stage before", "paper (%)", "defaults (%)", "paper / defaults"]
    table = report.render_table(header, cells, align="lrrr")
    return table + f"\nkept least by the paper mode against the defaults: {stage} (x {ratio:.2f})\n"


SUMMARY_HEADER = [
    "sequence",
    "variant",
    "seeds",
    "queries",
    "near (% of queries)",
    "near Top-1 (% of near)",
    "accepted (true)",
    "Top-1 all (%)",
    "Recall@5 m (%)",
]


def _mean_std(values: Sequence[float], digits: int = 1) -> str:
    """``mean ± std`` (population std over the seeds) of finite ``values``, ``-`` when none."""
    v = np.array([x for x in values if math.isfinite(x)], dtype=float)
    if len(v) == 0:
        return report.MISSING
    return f"{v.mean():.{digits}f} ± {v.std():.{digits}f}"


def pooled(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """One seed's rows of several sequences (one variant) added up: the counts summed, the shares
    recomputed from the sums (``near_share``, ``recall_near_top1``, ``recall_top1``), and
    ``recall_5m`` weighted by the sequences' frames (as the benchmark's frame-weighted average)."""
    total = {
        k: sum(int(r[k]) for r in rows) for k in ("queries", "near", "near_top1", "accepted", "accepted_true")
    }
    frames = sum(int(r.get("frames", 0)) for r in rows)
    r5 = metrics.recall_key(RADIUS_M)
    total["frames"] = frames
    total["near_share"] = total["near"] / total["queries"] if total["queries"] else math.nan
    total["recall_near_top1"] = total["near_top1"] / total["near"] if total["near"] else math.nan
    hits = sum(float(r["recall_top1"]) * int(r["queries"]) for r in rows if int(r["queries"]))
    total["recall_top1"] = hits / total["queries"] if total["queries"] else math.nan
    total[r5] = sum(float(r[r5]) * int(r.get("frames", 0)) for r in rows) / frames if frames else math.nan
    return total


def render_over_seeds(rows: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> str:
    """Per sequence and variant, over the seeds of ``rows`` (keyed ``"<sequence>/<seed>"``, then
    variant, as :func:`run` gives them): mean ± std of each figure, the counts of queries and
    accepted as means; then every variant pooled over the sequences of each seed
    (:func:`pooled`), "all". Percentages of the shares."""
    by: dict[str, dict[str, list[Mapping[str, Any]]]] = {}  # sequence -> variant -> a row per seed
    per_seed: dict[str, dict[str, list[Mapping[str, Any]]]] = {}  # variant -> seed -> a row per sequence
    for where, variants in rows.items():
        seq, seed = where.split("/")
        for name, r in variants.items():
            by.setdefault(seq, {}).setdefault(name, []).append(r)
            per_seed.setdefault(name, {}).setdefault(seed, []).append(r)
    r5 = metrics.recall_key(RADIUS_M)

    def line(seq: str, name: str, rs: Sequence[Mapping[str, Any]]) -> list[str]:
        return [
            seq, name, str(len(rs)),
            _mean_std([float(r["queries"]) for r in rs], 0),
            _mean_std([100.0 * float(r["near_share"]) for r in rs]),
            _mean_std([100.0 * float(r["recall_near_top1"]) for r in rs]),
            f"{np.mean([r['accepted'] for r in rs]):.1f} ({np.mean([r['accepted_true'] for r in rs]):.1f})",
            _mean_std([100.0 * float(r["recall_top1"]) for r in rs]),
            _mean_std([100.0 * float(r[r5]) for r in rs]),
        ]  # fmt: skip

    cells = [line(seq, name, rs) for seq in sorted(by) for name, rs in by[seq].items()]
    for name, by_seed in per_seed.items():
        cells.append(line("all", name, [pooled(rs) for _, rs in sorted(by_seed.items())]))
    return report.render_table(SUMMARY_HEADER, cells, align="ll" + "r" * (len(SUMMARY_HEADER) - 2))


def git_commit() -> str:
    """``git rev-parse --short HEAD`` of the checkout (read only), ``unknown`` without git."""
    try:
        res = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=False, cwd=REPO
        )
    except OSError:
        return "unknown"
    return res.stdout.strip() or "unknown"


def main(argv: Sequence[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sequences", default="07", help="comma-separated KITTI sequences")
    p.add_argument("--seeds", default="0", help="comma-separated simulator seeds")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument(
        "--only",
        action="append",
        default=[],
        help="run the paper mode, the defaults and only the variants naming this text (repeatable)",
    )
    p.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data")
    p.add_argument("--json", type=Path, default=None, help="write every row to this file")
    p.add_argument(
        "--render",
        type=Path,
        nargs="+",
        default=None,
        help="print the tables of --json files (their rows merged, e.g. one file per seed), run nothing",
    )
    args = p.parse_args(argv)
    if args.render is not None:
        print_tables(merged([report.read_results_json(path) for path in args.render]))
        return
    sequences = [s for s in args.sequences.split(",") if s]
    seeds = [int(s) for s in args.seeds.split(",") if s]

    def say(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    say(machine())
    out = run(sequences, seeds, data_dir=args.data, workers=args.workers, only=args.only, log=say)
    out["meta"] = {
        "command": shlex.join([".venv/bin/python", "-m", "benchmarks.waterfall", *(argv or sys.argv[1:])]),
        "commit": git_commit(),
        "date": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "machine": machine(),
        "workers": args.workers,
        "wall": bm.format_seconds(out["wall_s"]),
    }
    if args.json is not None:
        report.write_results_json(args.json, out)
    print_tables(out)


def merged(runs: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Several runs' outputs as one: their rows merged (a later run's row of the same sequence,
    seed and variant replaces an earlier one's), the first run's ``meta`` with the commands and
    commits of all of them."""
    rows: dict[str, dict[str, Any]] = {}
    for out in runs:
        for where, variants in out["rows"].items():
            rows.setdefault(where, {}).update(variants)
    metas = [out["meta"] for out in runs]
    meta = dict(metas[0])
    for key in ("command", "commit", "wall"):
        meta[key] = "; ".join(str(m[key]) for m in metas)
    return {"variants": runs[0]["variants"], "rows": rows, "meta": meta}


def print_tables(out: Mapping[str, Any]) -> None:
    """The tables of a run (:func:`run` with its ``meta``) on stdout."""
    meta = out["meta"]
    print(f"{meta['command']}\ncommit {meta['commit']}, {meta['wall']}, {meta['machine']}\n")
    for where, rows in out["rows"].items():
        seq, seed = where.split("/")
        print(render(rows, title=f"KITTI {seq}, seed {seed}: InterKey's stages"))
        print(render_shares(rows))
        for name, r in rows.items():
            for v in violations(r):
                print(f"not a waterfall: {where} {name}: {v}")
    if len({where.split("/")[1] for where in out["rows"]}) > 1:
        print("Over the seeds (mean ± std; accepted: mean count, of them true):\n")
        print(render_over_seeds(out["rows"]))


if __name__ == "__main__":
    main()
