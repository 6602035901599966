"""The real-windows benchmark on a chosen set of windows (``interkey benchmark --real``).

Every window of real labelled KITTI scans, every method, the defaults and the paper mode, and
the simulator at the same poses (seeds 0-5 unless told), with the table on stdout and
``real_windows.json``, ``real_windows.md`` and a picture per window under ``--out``. The default
window is KITTI 00 frames 0-2, the three sweeps the earlier ``benchmarks/real_frames.py``
measured (the simulator beside them, both modes); ``--windows`` takes any others, e.g.
``00:0-9,05:0-9,08:0-9``, and ``--windows all`` every run of labelled frames under ``--real``.

    python -m benchmarks.real_windows [--real ../shared/data/real_kitti/sequences]
        [--data ../shared/data] [--windows 00:0-2] [--seeds 0,1,2,3,4,5] [--config FILE]
        [--out out/real_windows_bench]

Prints the wall time and the machine after the command's own output.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

from interkey.cli import main as cli_main

DEFAULT_WINDOWS = "00:0-2"


def command(args: argparse.Namespace) -> list[str]:
    """The ``interkey benchmark --real`` argument list that ``args`` stand for."""
    argv = ["benchmark", "--real", args.real, "--data", args.data, "--seeds", args.seeds, "-o", args.out]
    if args.windows != "all":
        argv += ["--windows", args.windows]
    if args.config:
        argv += ["--config", args.config]
    return argv


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The script's options (module docstring)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--real", default="../shared/data/real_kitti/sequences")
    p.add_argument("--data", default="../shared/data")
    p.add_argument("--windows", default=DEFAULT_WINDOWS, help="SEQ:FIRST-LAST,... or 'all'")
    p.add_argument("--seeds", default="0,1,2,3,4,5")
    p.add_argument("--config", default=None)
    p.add_argument("--out", default="out/real_windows_bench")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    start = time.perf_counter()
    try:
        cli_main(command(args))
        code = 0
    except SystemExit as exc:  # the CLI exits with its own code (2 on bad input)
        code = int(exc.code or 0)
    print(f"wall {time.perf_counter() - start:.1f} s on {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} CPUs, Python {platform.python_version()}")  # fmt: skip
    return code


if __name__ == "__main__":
    raise SystemExit(main())
