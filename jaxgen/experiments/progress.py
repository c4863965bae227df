"""Progress over a study's weighted pieces: a rich bar with ETA on a terminal, one line per
finished piece in a log (``jaxgen._io.progress``), or nothing when disabled."""

from __future__ import annotations

from typing import Any

from jaxgen._io import progress


class PieceProgress:
    """``start(text)`` names the piece now running; ``done(weight, text)`` advances and logs."""

    def __init__(self, enabled: bool, total: float):
        self._bar = None
        if enabled:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                SpinnerColumn,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self._bar = progress(
                SpinnerColumn(),
                TextColumn("[progress.description]{task.description}"),
                BarColumn(),
                TextColumn("{task.percentage:>3.0f}%"),
                TimeElapsedColumn(),
                TextColumn("ETA"),
                TimeRemainingColumn(),
                console=Console(log_path=False),
                transient=False,
                interval=0.0,  # in a log: one line per finished piece
            )
            self._task = self._bar.add_task("starting", total=total)

    def __enter__(self) -> PieceProgress:
        if self._bar is not None:
            self._bar.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._bar is not None:
            self._bar.update(self._task, description="done")
            self._bar.stop()

    def start(self, text: str) -> None:
        if self._bar is not None:
            self._bar.update(self._task, description=text)

    def done(self, weight: float, text: str) -> None:
        if self._bar is not None:
            self._bar.advance(self._task, weight)
            self._bar.console.log(text)
