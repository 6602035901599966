"""`interkey evaluate`, `interkey benchmark` and `interkey demo`: judge runs the way the paper does."""

from __future__ import annotations

import dataclasses
import os
import shlex
import time
from pathlib import Path
from typing import TYPE_CHECKING

import typer

from ..errors import InterkeyError
from ..evaluation.published import SEQUENCES
from .app import (
    ConfigOption,
    ForceOption,
    app,
    console,
    err_console,
    load_config,
    out_option,
    progress_bar,
)
from .run_cmds import (
    CloudTopicOption,
    FormatOption,
    GeorefOption,
    GroundTruthTopicOption,
    LabelFieldOption,
    LabelMapOption,
    LabelsOption,
    OdometryFrameOption,
    OdometryOption,
    OdometryTopicOption,
    SequenceOption,
    read_sequence,
)

if TYPE_CHECKING:
    from ..config import Config
    from ..evaluation import accuracy as bm


def _methods(text: str | None) -> tuple[str, ...]:
    """The ``--methods`` list (default: every descriptor method and localization baseline), each
    name checked."""
    from ..methods import LOCALIZERS, METHODS

    known = (*METHODS, *LOCALIZERS)
    if text is None:
        return known
    names = tuple(m.strip() for m in text.split(",") if m.strip())
    bad = [m for m in names if m not in known]
    if bad or not names:
        raise InterkeyError(
            f"--methods: unknown method {bad[0] if bad else text!r} (choose from {', '.join(known)})"
        )
    return names


MethodsOption = typer.Option(
    None,
    "--methods",
    help="Comma-separated methods to compare: the descriptor methods interkey, scan-context, brisk, "
    "brisk-cv (OpenCV's BRISK) and the localization baseline osm-context (default: all).",
)


def _report(
    out: Path,
    runs: dict[str, dict[str, bm.MethodRun]],
    bundles: dict[str, bm.MapBundle],
    cfg: Config,
    *,
    label: str,
    extra: dict[str, object] | None = None,
    published: bool = True,
    other_seeds: dict[int, dict[str, dict[str, bm.MethodRun]]] | None = None,
    workers: int = 1,
) -> dict[str, object]:
    """``results.json``, ``tables.md``, ``config.yaml``, every run's GeoJSON / GPX and every
    sequence's figures in ``out`` (figures and files of the first seed's runs, ``runs``; the
    tables over all seeds; the figures drawn on up to ``workers`` processes)."""
    from ..evaluation import accuracy as bm
    from ..viz.results import plot_sequences

    summary = bm.write_report(
        out, runs, bundles, cfg, label=label, extra=extra, published=published, other_seeds=other_seeds
    )
    figures = {
        s: {
            "evaluations": {m: mr.evaluation for m, mr in by_method.items()},
            "data": bundles[s].data,
            "intersections_xy": bundles[s].intersections_xy,
            "projection": bundles[s].projection,
        }
        for s, by_method in runs.items()
    }
    plot_sequences(out, figures, workers=workers)
    from ..viz.html_report import write_html_report

    write_html_report(out, runs, bundles, title=label)  # index.html, embedding the tables and figures
    return summary


def _print_tables(summary: dict, label: str, *, published: bool = True) -> None:
    from ..evaluation import accuracy as bm

    console.print(
        bm.render_tables(summary, fmt="text", label=label, published=published),
        highlight=False,
        soft_wrap=True,
        markup=False,
    )


@app.command("evaluate")
def evaluate(
    run_dir: Path = typer.Argument(
        ..., help="Run folder written by `interkey localize`.", show_default=False
    ),
    sequence: Path = SequenceOption,
    out: Path = out_option("Folder for results.json, tables.md, plots, GeoJSON / GPX and evo/ files."),
    fmt: str | None = FormatOption,
    labels: Path | None = LabelsOption,
    odometry: str | None = OdometryOption,
    odometry_frame: str | None = OdometryFrameOption,
    label_field: str | None = LabelFieldOption,
    label_map: str | None = LabelMapOption,
    cloud_topic: str | None = CloudTopicOption,
    odometry_topic: str | None = OdometryTopicOption,
    ground_truth_topic: str | None = GroundTruthTopicOption,
    georef: Path | None = GeorefOption,
    db: Path | None = typer.Option(
        None, "--db", help="The run's database (default: the one run.json names)."
    ),
    config: Path | None = ConfigOption,
    force: bool = ForceOption,
) -> None:
    """Judge one localization run against the sequence's ground truth.

    Metrics, tables and plots of a run on a sequence with ground truth and a georeference (a
    user's own data, a simulated drive on any map), the run's trajectory and matches as GeoJSON
    and GPX with their errors, and evo/ground_truth.tum + evo/estimate.tum in one frame for
    `evo_ape tum`. The run's own config.yaml is used unless --config is given."""
    import numpy as np

    from ..evaluation import accuracy as bm
    from ..evaluation.evaluate import evaluate_run
    from ..exports import write_evo_files
    from ..fileio import atomic_dir
    from ..osm.read import read_map
    from ..run_folder import read_run

    # OUT is claimed before the work and filled as a temporary sibling that replaces it at the end.
    inputs = (run_dir, sequence, labels, georef, db, config)
    with atomic_dir(out, marker=bm.REPORT_MARKER, inputs=inputs, force=force) as tmp:
        saved = read_run(run_dir, db=db)
        cfg = load_config(config if config is not None else run_dir / "config.yaml")
        seq = read_sequence(
            sequence, fmt=fmt, labels=labels, odometry=odometry, odometry_frame=odometry_frame,
            label_field=label_field, cloud_topic=cloud_topic, odometry_topic=odometry_topic,
            ground_truth_topic=ground_truth_topic, georef=georef, label_map=label_map,
        )  # fmt: skip
        if len(seq) != len(saved.result.poses):
            raise InterkeyError(
                f"{run_dir}: the run has {len(saved.result.poses)} frames, the sequence {sequence} {len(seq)}"
            )
        if saved.database is not None:
            bundle = bm.MapBundle.from_database(saved.database)
            map_xy, nbytes = bm.matchable_xy(saved.database), saved.database.nbytes
        else:  # a localization baseline's run (OSM Context): its map, no database
            map_file = Path(str(saved.meta.get("map") or ""))
            if not map_file.is_file():
                raise InterkeyError(f"{run_dir}: the run's map {map_file} is not there")
            bundle = bm.prepare_map(read_map(map_file, projection=saved.projection), cfg, ())
            map_xy, nbytes = np.zeros((0, 2)), 4 * cfg.osm_context.bins
        gt = bm.ground_truth_in(seq, saved.projection)
        ev = evaluate_run(
            list(saved.result.queries),
            saved.result.poses,
            gt,
            map_xy,
            cfg.evaluation,
            sequence=seq.name,
            method=saved.result.method,
            descriptor_bytes=nbytes,
            matches_intersections=saved.database is not None,
            times=seq.times,
        )
        runs = {seq.name: {saved.result.method: bm.MethodRun(run=saved.result, evaluation=ev)}}
        # A user's run is not one of the paper's sequences: its own columns, no published rows.
        label = f"sequence {seq.name}, run {run_dir.resolve()}"
        summary = _report(tmp, runs, {seq.name: bundle}, cfg, label=label, published=False)
        evo = write_evo_files(tmp / "evo", seq.times, saved.result.poses, gt)
    ground_truth, estimate = (out / p.relative_to(tmp) for p in evo)
    _print_tables(summary, label, published=False)
    if ev.matches_intersections:  # the words and numbers of `interkey localize`
        console.print(str(ev.counts), highlight=False)
    console.print(f"report written to {out}")
    rmse = ev.to_dict()["position_rmse_m"]
    console.print(
        f"evo: evo_ape tum {ground_truth} {estimate}  (its rmse = position_rmse_m {rmse:.3f} m)",
        soft_wrap=True,
    )


def parse_seeds(text: str | None, default: int) -> list[int]:
    """``"0,1,2"`` -> [0, 1, 2] (distinct, in the order given); ``None`` -> ``[default]``."""
    if text is None:
        return [default]
    try:
        seeds = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise InterkeyError(f"--seeds: expected comma-separated integers, got {text!r}") from None
    if not seeds or min(seeds) < 0 or len(set(seeds)) != len(seeds):
        raise InterkeyError(f"--seeds: give distinct non-negative seeds, got {text!r}")
    return seeds


def worker_count(requested: int, jobs: int) -> int:
    """``--workers``: 0 means one per CPU core, never more than there are jobs; more than
    :data:`~interkey.bounds.WORKERS_PER_CORE` per core is refused."""
    from ..bounds import check_workers

    n = check_workers(requested) if requested > 0 else (os.cpu_count() or 1)
    return max(1, min(n, jobs))


SeedsOption = typer.Option(
    None,
    "--seeds",
    help="Comma-separated simulator seeds (default: sim.seed): every figure is the mean over them "
    "with its standard deviation.",
)
WorkersOption = typer.Option(
    0, "--workers", min=0, help="Worker processes for the jobs (sequence x seed); 0: one per CPU core."
)


@app.command("benchmark")
def benchmark(
    data: Path = typer.Option(
        Path("../shared/data"), "--data", help="The shared data folder (OSM maps, KITTI poses)."
    ),
    sequences: str = typer.Option(",".join(SEQUENCES), "--sequences", help="Comma-separated sequences."),
    methods: str | None = MethodsOption,
    seeds: str | None = SeedsOption,
    workers: int = WorkersOption,
    real: Path | None = typer.Option(
        None,
        "--real",
        help="Run the real-windows benchmark instead: every KITTI-layout folder NN/ under DIR with "
        "labelled scans (e.g. ../shared/data/real_kitti/sequences), every method, the defaults and "
        "the paper mode, and the simulator at the same poses (--seeds, default 0-5).",
        metavar="DIR",
    ),
    real_map: Path | None = typer.Option(
        None,
        "--map",
        help="With --real: match every window on this map (your own drive; no simulator beside it) "
        "instead of the benchmark's map of each KITTI sequence.",
    ),
    real_labels: str | None = typer.Option(
        None,
        "--labels",
        help="With --real: 'auto' labels every real scan with the shipped segmenter instead of its "
        "SemanticKITTI ground-truth labels (the model file can be swapped by $INTERKEY_SEGMENTER_MODEL).",
    ),
    windows: str | None = typer.Option(
        None,
        "--windows",
        help="With --real: the windows, SEQ:FIRST-LAST comma-separated (e.g. 00:0-2,00:0-9); "
        "default: each folder's runs of consecutive labelled frames.",
    ),
    out: Path | None = typer.Option(
        None,
        "-o",
        "--out",
        help="Folder for results.json, tables.md, plots and GeoJSON / GPX (default out/benchmark; "
        "with --real: real_windows.json, real_windows.md and a picture per window, default "
        "out/real_windows).",
    ),
    config: Path | None = ConfigOption,
    force: bool = ForceOption,
    resume: bool = typer.Option(
        False,
        "--resume",
        help="Reuse the jobs (sequence x seed) that an interrupted run with the same --out and the same "
        "options finished: they are kept in .OUT.jobs/ beside the output until a run completes; a job "
        "file of another configuration, method list, data folder or interkey version is not reused "
        "(one line says so) and is computed again. The results are those of an uninterrupted run.",
    ),
) -> None:
    """The KITTI-on-OSM benchmark of the paper's Tables III, IV and I.

    Real OSM maps and real KITTI trajectories, simulated LiDAR and drifting odometry; InterKey,
    Scan Context and BRISK on the same sites, OSM Context on the same keyframes, over one or
    several simulator seeds (mean and standard deviation of every figure); jobs (sequence x
    seed) on --workers processes; each finished job is kept on disk until the run completes, so
    that --resume after an interrupt computes only the missing ones. With --real: windows of real
    labelled KITTI scans instead."""
    from ..evaluation import accuracy as bm
    from ..evaluation.jobcache import job_key, kept_until_done
    from ..evaluation.parallel import map_jobs
    from ..fileio import atomic_dir, claim_output

    if resume and real is not None:
        raise InterkeyError("--resume applies to the simulated benchmark, not to --real")
    worker_count(workers, 1)  # an absurd --workers is refused before any work
    if real is not None:
        rw_out = out or Path("out/real_windows")
        _real_windows(
            real, data, real_map, windows, methods, seeds, rw_out, config, force=force, labels=real_labels
        )
        return
    if windows is not None or real_map is not None or real_labels is not None:
        raise InterkeyError("--windows and --map need --real DIR (the folders the windows are taken from)")
    out = out or Path("out/benchmark")

    inputs = (data, config)
    # Claimed (and locked) before any work; the job cache is removed after the report's swap,
    # still under the lock (evaluation.jobcache).
    with (
        claim_output(out, marker=bm.REPORT_MARKER, inputs=inputs, force=force) as claimed,
        kept_until_done(claimed) as cache,
        atomic_dir(out, marker=bm.REPORT_MARKER, inputs=inputs, force=force) as tmp,
    ):
        cfg = load_config(config)
        names = [s.strip() for s in sequences.split(",") if s.strip()]
        wanted = _methods(methods)
        seed_list = parse_seeds(seeds, cfg.sim.seed)
        root = bm.check_data_dir(data, names)
        start = time.perf_counter()
        bundles: dict[str, bm.MapBundle] = {}
        by_map: dict[str, bm.MapBundle] = {}
        for s in names:
            map_name = bm.SEQUENCE_MAP[s]
            if map_name not in by_map:
                data_map = bm.load_benchmark_map(root, s)
                with progress_bar(f"{map_name}: databases and OSM descriptors") as progress:
                    by_map[map_name] = bm.prepare_map(data_map, cfg, wanted, progress=progress)
            bundles[s] = by_map[map_name]
        jobs = [(s, seed) for seed in seed_list for s in names]
        key = job_key(cfg, methods=wanted, data_dir=root)
        done: dict[tuple[str, int], dict[str, bm.MethodRun]] = {}
        if resume:
            for job in jobs:
                cached, why = cache.load(job, key)
                if cached is not None:
                    done[job] = cached
                    _print_sequence_line(job, cached, note=" (reused)")
                elif why is not None:
                    err_console.print(
                        f"sequence {job[0]}, seed {job[1]}: not reusing {cache.path(job)}: {why}"
                    )
        else:
            cache.clear()
        todo = [job for job in jobs if job not in done]
        n_workers = worker_count(workers, len(todo))
        shared = {"bundles": bundles, "data_dir": root, "cfg": cfg}
        if n_workers == 1:
            for job in todo:
                with progress_bar(f"sequence {job[0]}, seed {job[1]}") as progress:
                    done[job] = bm.benchmark_job(job, progress=progress, **shared)
                cache.save(job, key, done[job])
                _print_sequence_line(job, done[job])
        else:
            # Longest drives first, so that no worker is left with a long one at the end.
            todo = bm.longest_first(todo, root)
            with progress_bar(f"{len(todo)} jobs on {n_workers} workers") as progress:
                computed = map_jobs(
                    bm.benchmark_job, todo, workers=n_workers, shared=shared, progress=progress,
                    on_result=lambda job, result: cache.save(job, key, result),
                )  # fmt: skip
            for job, result in zip(todo, computed, strict=True):
                done[job] = result
                _print_sequence_line(job, result)
        results = [done[job] for job in jobs]
        runs_by_seed: dict[int, dict[str, dict[str, bm.MethodRun]]] = {seed: {} for seed in seed_list}
        for (s, seed), result in zip(jobs, results, strict=True):
            runs_by_seed[seed][s] = result
        wall = time.perf_counter() - start
        label = "simulated LiDAR, real OSM + KITTI poses"
        if len(seed_list) > 1:
            label += f", {len(seed_list)} seeds"
        first = seed_list[0]
        summary = _report(
            tmp, runs_by_seed[first], bundles, bm.with_seed(cfg, first), label=label,
            extra={"wall_s": round(wall, 1), "workers": n_workers, "jobs_reused": len(jobs) - len(todo)},
            other_seeds={k: v for k, v in runs_by_seed.items() if k != first},
            workers=worker_count(workers, len(names)),
        )  # fmt: skip
    _print_tables(summary, label)
    console.print(
        f"benchmark of {len(names)} sequences x {len(seed_list)} seeds in {bm.format_seconds(wall)}; "
        f"report written to {out}"
    )


REAL_MARKER = "real_windows.json"
"""The marker of a real-windows folder: only a folder holding it is replaced by ``--real``."""


def _real_windows(
    root: Path,
    data: Path,
    map_path: Path | None,
    windows: str | None,
    methods: str | None,
    seeds: str | None,
    out: Path,
    config: Path | None,
    *,
    force: bool = False,
    labels: str | None = None,
) -> None:
    """``interkey benchmark --real``: every window of real labelled scans under ``root``, every
    method, both modes, and the simulator at the same poses (``seeds``, default 0-5; none on
    ``map_path``, a user's own map); ``labels="auto"``: the real scans segmented by the model."""
    import json

    from ..evaluation import real_windows as rw
    from ..fileio import atomic_dir, atomic_write_bytes, atomic_write_text
    from ..viz.site_pair import render_window_pair

    if labels not in (None, "auto"):
        raise InterkeyError(f"--labels: with --real only 'auto' (the segmenter), got {labels!r}")
    segmenter = None
    if labels == "auto":
        from ..segment.sequence import default_model

        segmenter = lambda _spec: default_model()  # noqa: E731
    cfg = load_config(config)
    specs = rw.parse_windows(windows) if windows is not None else rw.default_windows(root)
    # The simulator beside the real scans needs a benchmark sequence's KITTI route: none on --map.
    default_seeds = [] if map_path is not None else list(range(6))
    seed_list = parse_seeds(seeds, 0) if seeds is not None else default_seeds
    wanted = _methods(methods)
    rw.check_windows(root, specs, benchmark_maps=map_path is None)
    with atomic_dir(out, marker=REAL_MARKER, inputs=(root, data, map_path, config), force=force) as tmp:
        start = time.perf_counter()
        with progress_bar(f"{len(specs)} real windows, {len(seed_list)} seeds") as progress:
            result = rw.run_windows(
                root, data, specs, cfg, methods=wanted, seeds=seed_list, map_path=map_path,
                progress=progress, segmenter=segmenter,
            )  # fmt: skip
        for spec, ws in result.real_sites.items():
            pair = rw.window_pair(ws, result.bundle(spec), cfg)
            if pair is not None:
                png = render_window_pair(
                    pair.lidar, pair.map_site, pair.T_G_Lc, sequence=spec.sequence, frames=spec.frames,
                    distance_m=pair.distance_m, outer_radius_m=cfg.describe.outer_radius_m,
                )  # fmt: skip
                name = f"{spec.sequence}_f{spec.frames[0]}-{spec.frames[-1]}.png"
                atomic_write_bytes(tmp / "windows" / name, png)
        summary = rw.summary(result.records, seeds=seed_list, wall_s=time.perf_counter() - start)
        atomic_write_text(tmp / REAL_MARKER, json.dumps(summary, indent=1) + "\n")
        table = rw.render_table(result.records)
        atomic_write_text(tmp / "real_windows.md", rw.render_markdown(result.records, summary))
    how = "labels by the segmenter" if labels == "auto" else "SemanticKITTI ground-truth labels"
    console.print(f"Real KITTI scans, {how}; each window one query")
    console.print(table, highlight=False, soft_wrap=True)
    console.print(rw.render_ratios(summary), highlight=False, soft_wrap=True)
    console.print(f"real windows written to {out}")


def _print_sequence_line(job: tuple[str, int], result: dict[str, bm.MethodRun], *, note: str = "") -> None:
    """One line per finished job: each method's queries (keyframes) and Recall@5m (``note``
    after the job, e.g. that it was reused)."""
    from ..methods import LOCALIZERS

    if console.quiet:
        return
    parts = []
    for m, mr in result.items():
        ev = mr.evaluation
        what = f"{ev.extra['keyframes']} keyframes" if m in LOCALIZERS else f"{ev.queries} queries"
        parts.append(f"{m} ({what}) Recall@5m {ev.recall_km.get(5.0, float('nan')):.1%}")
    err_console.print(
        f"sequence {job[0]}, seed {job[1]}{note}: " + "; ".join(parts), highlight=False, soft_wrap=True
    )


DEMO_MARKER = "interkey_demo.json"
"""The marker of a demo folder: only a folder holding it is ever replaced by `interkey demo`."""


@app.command("demo")
def demo(
    out: Path = out_option(
        "Folder for the town, database, sequence, run and report.", default=Path("out/demo")
    ),
    seed: int | None = typer.Option(
        None, "--seed", min=0, help="Seed of the town, the route and the simulation (default: sim.seed)."
    ),
    length: float = typer.Option(
        3000.0, "--length", min=200.0, help="Length of the simulated drive, metres."
    ),
    config: Path | None = ConfigOption,
    force: bool = ForceOption,
) -> None:
    """The main job on the embedded default town, start to end.

    Generate the town, drive a route through it, simulate the LiDAR (kept in OUT/sequence, a
    KITTI folder with the keyframes' scans), build the databases, localize, evaluate, and print
    a headline and the tables (in full: OUT/report/tables.md). OUT/run and OUT/sequence are
    what `interkey evaluate` takes, OUT/report/evo what `evo_ape tum` takes; the last lines
    print both commands."""
    from ..bounds import check_route_length
    from ..datasets.sim import SimulatedSequence
    from ..evaluation import accuracy as bm
    from ..exports import write_evo_files
    from ..fileio import atomic_dir
    from ..lidar.keyframes import select_keyframes
    from ..methods import METHODS
    from ..osm.read import read_map
    from ..run_folder import write_run
    from ..sim.export import write_kitti
    from ..sim.town import write_town

    cfg = load_config(config)
    check_route_length(length)
    if seed is not None:
        cfg = cfg.replace(sim=dataclasses.replace(cfg.sim, seed=seed))
    seed = cfg.sim.seed
    with atomic_dir(out, marker=DEMO_MARKER, inputs=(config,), force=force) as tmp:
        start = time.perf_counter()
        town = write_town(tmp / "town.osm", seed=seed)
        data = read_map(town)
        with progress_bar("databases") as progress:
            bundle = bm.prepare_map(data, cfg, METHODS, progress=progress)
        bundle.databases["interkey"].save(tmp / "town.db")
        seq = SimulatedSequence.random(data, length, cfg.sim)
        # The keyframes' scans, as `interkey sim --keyframes-only` writes them: all that a run
        # reads, each simulated once; the run below reads them back from there.
        keyframes = select_keyframes(seq.odometry, cfg.keyframes)
        with progress_bar("simulating the keyframes") as progress:
            write_kitti(seq, tmp / "sequence", keyframes=keyframes, progress=progress)
        seq = seq.with_saved_scans(tmp / "sequence")
        with progress_bar("localizing") as progress:
            runs = bm.benchmark_sequence(seq, bundle, cfg, progress=progress)
        run = runs["interkey"].run
        # run.json names the database where it will be once the folder is in place.
        write_run(tmp / "run", run, cfg, bundle.databases["interkey"], seq, db_path=out / "town.db")
        label = f"simulated drive, town seed {seed}"
        summary = _report(
            tmp / "report", {seq.name: runs}, {seq.name: bundle}, cfg,
            label=label, extra={"wall_s": round(time.perf_counter() - start, 1)},
        )  # fmt: skip
        write_evo_files(
            tmp / "report" / "evo", seq.times, run.poses, bm.ground_truth_in(seq, bundle.projection)
        )
    console.print(demo_headline(summary, seq.name), highlight=False, soft_wrap=True)
    console.print()
    console.print(
        bm.render_tables(summary, fmt="text", label=label, narrow=True),
        highlight=False,
        soft_wrap=True,
        markup=False,
    )
    report, recheck = out / "report", out / "recheck"
    console.print(f"demo finished in {bm.format_seconds(time.perf_counter() - start)}")
    console.print(f"report with plots: {report} (tables in full: {report / 'tables.md'})", soft_wrap=True)
    console.print("re-check it from the files:")
    for command in (
        ["interkey", "evaluate", out / "run", "--sequence", out / "sequence", "-o", recheck],
        ["evo_ape", "tum", recheck / "evo" / "ground_truth.tum", recheck / "evo" / "estimate.tum"],
    ):
        console.print("  " + shlex.join(str(c) for c in command), highlight=False, soft_wrap=True)


def demo_headline(summary: dict, sequence: str, method: str = "interkey") -> str:
    """The demo's first line (under 100 columns): ``method``'s Recall@5 m over the frames of
    ``sequence`` (one of ``summary``'s, :func:`interkey.evaluation.accuracy.summarize`) and the
    drive's length by its ground truth, beside the paper's frame-weighted average on real KITTI
    (Table IV, :mod:`interkey.evaluation.published`)."""
    from ..evaluation import metrics
    from ..evaluation.published import TABLE_IV, display_name

    recall = summary["methods"][method]["sequences"][sequence][metrics.recall_key(5.0)]
    km = summary["data"][sequence]["distance_km"]
    shown = "-" if recall is None else f"{100.0 * recall:.1f} %"
    return (
        f"{display_name(method)}: {shown} of frames within 5 m on a simulated {km:.1f} km drive; "
        f"the paper: {TABLE_IV[method].average:.1f} % on real KITTI"
    )
