"""Output helpers shared by the library, the CLI and the benchmarks.

* Atomic file writes: every file jaxgen writes appears whole or not at all. Write into a
  temporary file in the target's folder, then ``os.replace`` it onto the target (atomic on
  POSIX); on any failure the temporary file is removed and an existing target is left as it was.
* ``json_safe``: one JSON cleaning (numpy -> Python, NaN / inf -> None, tuples -> lists).
* ``progress``: a rich bar on a terminal, whole plain lines in a log file or a pipe.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import functools
import io
import json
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


# ------------------------------------------------------------------ pickle-free trees
# Resumable pieces and other Python values are stored as one ``.npz``: every array (and numpy
# scalar, so its dtype survives) as an entry, and the structure as JSON in the entry
# ``__tree__``. Loading uses ``allow_pickle=False`` and rebuilds only the dataclasses the caller
# names, so a file received from someone else cannot run code (a pickle can).

TREE_FORMAT = "jaxgen-tree-v1"


def save_tree(path: str | os.PathLike, value: Any) -> Path:
    """Writes ``value`` (dicts with str keys, lists, tuples, None/bool/int/float/str, numpy or JAX
    arrays and scalars, and dataclasses of those) to ``path`` as ``.npz``, atomically.

    Raises:
      TypeError: a value of another type (or a dict key that is not a str).
    """
    import jax  # here, not at the top: the other helpers of this module need no jax

    arrays: dict[str, np.ndarray] = {}

    def encode(x: Any) -> Any:
        if x is None or isinstance(x, (bool, str)):
            return x
        if isinstance(x, (int, float)) and not isinstance(x, np.generic):
            return {"__float__": repr(x)} if isinstance(x, float) and not math.isfinite(x) else x
        if isinstance(x, (np.ndarray, np.generic, jax.Array)):
            name = f"a{len(arrays)}"
            array = np.asarray(x)
            if array.dtype == object:
                raise TypeError(f"cannot store an object array ({array.shape})")
            arrays[name] = array
            return {"__array__": name, "scalar": isinstance(x, np.generic)}
        if isinstance(x, dict):
            bad = [k for k in x if not isinstance(k, str)]
            if bad:
                raise TypeError(f"dict keys must be str, got {bad[0]!r}")
            return {"__dict__": {k: encode(v) for k, v in x.items()}}
        if isinstance(x, tuple):
            return {"__tuple__": [encode(v) for v in x]}
        if isinstance(x, list):
            return [encode(v) for v in x]
        if dataclasses.is_dataclass(x) and not isinstance(x, type):
            fields = {f.name: encode(getattr(x, f.name)) for f in dataclasses.fields(x)}
            return {"__dataclass__": type(x).__qualname__, "fields": fields}
        raise TypeError(f"cannot store a {type(x).__module__}.{type(x).__qualname__}")

    tree = json.dumps({"format": TREE_FORMAT, "value": encode(value)})
    buffer = io.BytesIO()
    np.savez(buffer, __tree__=np.array(tree), **arrays)
    return atomic_write_bytes(path, buffer.getvalue())


def load_tree(path: str | os.PathLike, classes: dict[str, type] | None = None) -> Any:
    """Reads a file of ``save_tree``; dataclasses are rebuilt from ``classes`` (qualname -> class)
    only, never imported by name.

    Raises:
      ValueError: not such a file, or it names a dataclass outside ``classes``.
    """
    classes = classes or {}
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        doc = json.loads(str(arrays.pop("__tree__")[()]))
    except (OSError, ValueError, KeyError) as err:
        raise ValueError(f"{path} is not a readable jaxgen tree file: {err}") from None
    if not isinstance(doc, dict) or doc.get("format") != TREE_FORMAT:
        raise ValueError(f"{path} is not a {TREE_FORMAT} file")

    def decode(x: Any) -> Any:
        if isinstance(x, list):
            return [decode(v) for v in x]
        if not isinstance(x, dict):
            return x
        if "__array__" in x:
            array = arrays[x["__array__"]]
            return array[()] if x.get("scalar") else array
        if "__float__" in x:
            return float(x["__float__"])
        if "__dict__" in x:
            return {k: decode(v) for k, v in x["__dict__"].items()}
        if "__tuple__" in x:
            return tuple(decode(v) for v in x["__tuple__"])
        if "__dataclass__" in x:
            name = x["__dataclass__"]
            if name not in classes:
                raise ValueError(f"{path} names a type {name!r} this reader does not build")
            return classes[name](**{k: decode(v) for k, v in x["fields"].items()})
        raise ValueError(f"{path} has an unknown node {sorted(x)}")

    return decode(doc["value"])
