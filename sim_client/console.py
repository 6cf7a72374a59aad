"""The consoles of the ``sim_client`` commands and their one way to stop with an error."""

from __future__ import annotations

import sys
from enum import StrEnum
from typing import NoReturn

import typer
from rich.console import Console
from rich.markup import escape

#: tables and reports on stdout (160 columns when stdout is not a terminal, so piped tables do not wrap)
out = Console(width=None if sys.stdout.isatty() else 160)
#: notes, progress bars and errors on stderr
err = Console(stderr=True)


def report_console() -> Console:
    """A stdout console at the terminal's width (80 columns when piped), no highlighting: ``sim_client results``."""
    return Console(highlight=False, soft_wrap=False)


class OutputFormat(StrEnum):
    """What a command prints on stdout: a Rich table or JSON."""

    table = "table"
    json = "json"


#: a command's arguments or inputs cannot be used
EXIT_USAGE = 2
#: a run was stopped by Ctrl-C or SIGTERM
EXIT_INTERRUPTED = 130


def fail(message: str, code: int = EXIT_USAGE) -> NoReturn:
    """Print ``error: MESSAGE`` as one line on stderr and exit with ``code``."""
    err.print(f"[bold red]error:[/] {escape(message)}", highlight=False, soft_wrap=True)
    raise typer.Exit(code)
