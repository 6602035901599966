"""``python -m interkey`` and the ``interkey`` script: the command line, with interrupts handled
from the moment interkey's own code runs.

Importing the command line takes about a second (typer, rich, numpy); a Ctrl-C or SIGTERM in
that time would otherwise print a ``KeyboardInterrupt`` traceback. This module imports nothing
before its handlers are in place. (The interpreter's own start-up, the few tens of milliseconds
before this module runs, is beyond any Python program's reach.)
"""

from __future__ import annotations

import os
import signal
import sys

from .signals import ending_signals  # signal and threading only: nothing to wait for


def _ignore_group_signals_in_a_worker() -> None:
    """In a process that ``multiprocessing`` spawned from the command line (a Dask worker of
    ``build-db --workers``, ``benchmark``): ignore SIGINT and SIGHUP, which a terminal sends to
    the whole process group. The command itself handles them and closes its cluster, which ends
    the workers; a worker that took them would print its own traceback. A spawned child imports
    the parent's main module (this one) before anything else of it, so this runs a few tens of
    milliseconds after the child starts (``interkey.cluster.dask_setup`` covers other parents).
    The test is multiprocessing's own marker of a child unpickling its parent's state
    (``current_process()._inheriting``); in the command itself multiprocessing is not even
    imported yet."""
    mp = sys.modules.get("multiprocessing.process")
    if mp is not None and getattr(mp.current_process(), "_inheriting", False):
        for name in ("SIGINT", "SIGHUP"):
            if hasattr(signal, name):
                signal.signal(getattr(signal, name), signal.SIG_IGN)
        # A spawned child never runs main(): its heap is set here (interkey.allocator).
        from .allocator import keep_freed_memory

        keep_freed_memory()


_ignore_group_signals_in_a_worker()


def _terminate(signum: int, frame: object) -> None:
    from .errors import Terminated

    raise Terminated(signum)


def _stop_importing(signum: int, frame: object) -> None:
    """Ctrl-C or SIGTERM while the command line is imported: one line and exit 130 / 143 at once.
    Raising there could land in the import system's own callbacks (a module lock's weakref
    callback), where Python prints the exception as "ignored" with its traceback; nothing has been
    written yet, so there is nothing to clean up."""
    os.write(2, b"interrupted\n" if signum == signal.SIGINT else b"terminated\n")
    os._exit(128 + signum)


def main() -> None:
    """Entry point of the ``interkey`` script and of ``python -m interkey``."""
    signal.signal(signal.SIGINT, _stop_importing)
    ending = ending_signals()
    for s in ending:
        signal.signal(s, _stop_importing)
    try:
        from .allocator import keep_freed_memory  # ctypes only

        keep_freed_memory()
        from .cli import main as cli_main

        signal.signal(signal.SIGINT, signal.default_int_handler)
        for s in ending:
            signal.signal(s, _terminate)
        # Inside the same guard: the command line's own set-up, before its handlers take over,
        # is still start-up to the user.
        cli_main()
    except SystemExit:
        raise
    except BaseException as exc:
        _exit_if_interrupted(exc)
        raise


def _exit_if_interrupted(exc: BaseException) -> None:
    """Exit 130 / 143 with one line if ``exc`` is (or was caused by) Ctrl-C or SIGTERM. Python 3.11
    wraps an exception raised while a class body's descriptors are set up (a dataclass being
    defined, as the import runs) in a ``RuntimeError`` whose cause it is."""
    seen: set[int] = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            sys.stderr.write("interrupted\n")
            sys.exit(130)
        if type(e).__name__ == "Terminated":
            sys.stderr.write(f"{getattr(e, 'message', 'terminated')}\n")
            sys.exit(getattr(e, "exit_code", 143))
        seen.add(id(e))
        e = e.__cause__ or e.__context__


if __name__ == "__main__":
    main()
