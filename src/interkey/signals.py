"""The signals that end a command, and holding them back for a moment.

SIGINT (Ctrl-C) raises ``KeyboardInterrupt``; SIGTERM and SIGHUP (the terminal closed) raise
:class:`~interkey.errors.Terminated` (the command line installs the handlers,
``interkey/__main__.py`` and ``interkey.cli.main``), so that all three unwind alike: temporary
output removed, locks released, the cluster closed (``docs/reliability.md``, "Signals").
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager


def ending_signals() -> tuple[int, ...]:
    """The signals that end a command like SIGTERM: SIGTERM, and SIGHUP (the terminal closed)
    unless it is ignored (``nohup interkey ...`` must go on); SIGHUP is absent on Windows."""
    hup = getattr(signal, "SIGHUP", None)
    keep_hup = hup is not None and signal.getsignal(hup) is not signal.SIG_IGN
    return (signal.SIGTERM, hup) if keep_hup else (signal.SIGTERM,)  # type: ignore[return-value]


@contextmanager
def signals_held() -> Iterator[None]:
    """SIGINT and the :func:`ending_signals` held back for the block (in the main thread) and
    delivered after it.

    The Python handlers are swapped for one that only records the signal, then restored and the
    recorded signals raised again. (A thread's signal mask would not do: the kernel hands a
    process-directed signal to any thread that does not block it, e.g. one of numba's or Dask's,
    and Python then runs the handler in the main thread at once.)"""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []

    def record(signum: int, _frame: object) -> None:
        pending.append(signum)

    old = {s: signal.signal(s, record) for s in (signal.SIGINT, *ending_signals())}
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler if handler is not None else signal.SIG_DFL)
        for s in dict.fromkeys(pending):
            signal.raise_signal(s)


__all__ = ["ending_signals", "signals_held"]
