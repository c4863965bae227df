"""Output helpers shared by the library, the CLI and the benchmarks.

* Atomic file writes: every file jaxgen writes appears whole or not at all. Write into a
  temporary file in the target's folder, then ``os.replace`` it onto the target (atomic on
  POSIX); on any failure the temporary file is removed and an existing target is left as it was.
* ``json_safe``: one JSON cleaning (numpy -> Python, NaN / inf -> None, tuples -> lists).
* ``progress``: a rich bar on a terminal, whole plain lines in a log file or a pipe.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import functools
import math
import os
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = "") -> Iterator[Path]:
    """Yields a temporary path next to ``path``; moves it onto ``path`` if the block succeeds.

    For writers that want a file name (``savefig``, PIL). ``suffix`` ends the temporary name, for
    writers that infer the format from it (e.g. ``".gif"``).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=f".tmp{suffix}")
    os.close(fd)
    os.chmod(tmp, 0o644)  # mkstemp creates 0600; results are meant to be shared
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Writes ``data`` to ``path`` atomically (flushed to disk before the rename)."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
    return Path(path)


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """``atomic_write_bytes`` for UTF-8 text."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def json_safe(value: Any) -> Any:
    """JSON-safe copy: numpy -> Python, NaN / inf -> None, tuples -> lists, keys -> str."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer, int)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    return value


# ---------------------------------------------------------------------------------- progress
# Piped into a file or a CI log, a rich ``Progress`` renders once into 80 columns and cuts its
# fields (``12/…``, ``eta 0:00…``). ``progress(...)`` returns rich's bar when the console is a
# terminal and otherwise ``LogProgress``: the same ``add_task`` / ``update`` / ``advance`` calls,
# written as one whole line per update (at most every ``interval`` seconds, and always the
# last), e.g. ``training: 3/20 chunks (15%) | 120,431 env-steps/s | elapsed 0:00:31 | eta 0:02:40``.


def _clock(seconds: float | None) -> str:
    if seconds is None:
        return "-:--:--"
    return str(_dt.timedelta(seconds=int(round(seconds))))


class _Task:
    def __init__(self, description: str, total: float | None, completed: float, fields: dict):
        self.description = description
        self.total = total
        self.completed = completed
        self.fields = fields
        self.started = time.perf_counter()
        self.start_completed = completed
        self.last_print = -float("inf")


class LogProgress:
    """A rich-``Progress``-like object that prints whole lines instead of a live bar.

    ``describe(fields) -> str`` renders the task's extra fields (e.g. env-steps/s); the line
    then ends with elapsed time and an ETA from the rate of this run.
    """

    def __init__(
        self,
        console: Any = None,
        describe: Callable[[dict], str] | None = None,
        interval: float = 10.0,
        unit: str = "",
    ) -> None:
        from rich.console import Console

        self.console = console if console is not None else Console()
        self._describe = describe
        self._interval = interval
        self._unit = unit
        self._tasks: list[_Task] = []

    def __enter__(self) -> LogProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> None:
        pass

    def stop(self) -> None:
        for task in self._tasks:
            if task.last_print < task.started:  # nothing printed yet: say where it ended
                self._print(task)

    def add_task(
        self, description: str, total: float | None = None, completed: float = 0, **fields: Any
    ) -> int:
        self._tasks.append(_Task(description, total, completed, fields))
        return len(self._tasks) - 1

    def update(
        self,
        task_id: int,
        *,
        advance: float | None = None,
        completed: float | None = None,
        description: str | None = None,
        **fields: Any,
    ) -> None:
        task = self._tasks[task_id]
        if description is not None:
            task.description = description
        if completed is not None:
            task.completed = completed
        if advance:
            task.completed += advance
        task.fields.update(fields)
        now = time.perf_counter()
        finished = task.total is not None and task.completed >= task.total
        if (advance or completed is not None) and (
            finished or now - task.last_print >= self._interval
        ):
            self._print(task)
            task.last_print = now

    def advance(self, task_id: int, advance: float = 1) -> None:
        self.update(task_id, advance=advance)

    def _print(self, task: _Task) -> None:
        elapsed = time.perf_counter() - task.started
        done = task.completed - task.start_completed
        parts = [f"{task.description}: {task.completed:g}"]
        if task.total:
            parts[0] += f"/{task.total:g}{self._unit} ({100 * task.completed / task.total:.0f}%)"
        if self._describe is not None:
            parts.append(self._describe(task.fields))
        eta = None
        if task.total and done > 0:
            eta = elapsed / done * max(task.total - task.completed, 0)
        parts += [f"elapsed {_clock(elapsed)}", f"eta {_clock(eta)}"]
        self.console.print(" | ".join(parts), soft_wrap=True, markup=False, highlight=False)


def progress(
    *columns: Any,
    console: Any = None,
    describe: Callable[[dict], str] | None = None,
    interval: float = 10.0,
    unit: str = "",
    **kwargs: Any,
) -> Any:
    """rich ``Progress(*columns, **kwargs)`` on a terminal, else ``LogProgress``."""
    from rich.console import Console
    from rich.progress import Progress

    console = console if console is not None else Console()
    if console.is_terminal:
        return Progress(*columns, console=console, **kwargs)
    return LogProgress(console, describe=describe, interval=interval, unit=unit)


def git_provenance(path: str | os.PathLike | None = None) -> dict[str, Any]:
    """``{"git_commit": sha, "git_dirty": bool}`` of the checkout holding ``path`` (default:
    jaxgen's own source); both None when jaxgen is not run from a git checkout (an installed
    wheel) or git is missing. Dirty means tracked files differ from the commit (untracked files,
    e.g. results folders, do not count)."""
    import subprocess

    where = Path(path) if path is not None else Path(__file__).resolve().parent
    try:
        run = functools.partial(
            subprocess.run, cwd=where, capture_output=True, text=True, timeout=10, check=True
        )
        commit = run(["git", "rev-parse", "HEAD"]).stdout.strip()
        status = run(["git", "status", "--porcelain", "--untracked-files=no"]).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return {"git_commit": None, "git_dirty": None}
    return {"git_commit": commit or None, "git_dirty": bool(status)}
