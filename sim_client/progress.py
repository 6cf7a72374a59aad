"""The progress bar and the stop of the simulator's long jobs (replay, paper, train): one look, one place."""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn


def day_progress(console: Console, *, disable: bool) -> Progress:
    """A bar of simulated days: the task's description, done/total, an ``info`` field, elapsed and remaining time."""
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[info]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console,
        disable=disable,
    )


def _raise_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


@contextmanager
def sigterm_interrupts() -> Iterator[None]:
    """Within the block a SIGTERM (``kill``, ``docker stop``) stops the job as Ctrl-C does: it raises
    ``KeyboardInterrupt``, so the days already finished are kept and the run is marked interrupted.

    Outside the main thread (where Python cannot set handlers) it does nothing. Worker processes forked
    inside the block inherit the handler: their initialisers call ``default_sigterm`` so the parent's
    ``Pool.terminate`` ends them quietly."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def default_sigterm() -> None:
    """In a pool's worker process: SIGTERM ends it (the parent stops its pool that way), Ctrl-C is the parent's."""
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
