"""Deferred interruption: SIGINT / SIGTERM ask a long run to stop at its next safe point.

Python's default SIGINT handler raises ``KeyboardInterrupt`` wherever the main thread is, also
inside a jitted call while XLA's threads are still compiling or running. The exception then
unwinds past live C++ state, and the interpreter's shutdown segfaulted (exit -11) in
``jaxgen train`` when Ctrl-C came in the first seconds of a run. Here the first signal only sets
a flag; the training loop checks it at every chunk boundary, saves a checkpoint and stops with
``TrainingInterrupted``. A second signal ends the process at once with ``os._exit(130)`` (no
interpreter shutdown, so no crash); the last checkpoint on disk is complete, because orbax
writes each one to a temporary folder and renames it.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from types import FrameType

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopRequest:
    """A context manager that turns SIGINT / SIGTERM into a flag; call it to read the flag.

    ``message`` is printed to stderr on the first signal. Outside the main thread (where
    handlers cannot be installed) it does nothing and the flag stays False.
    """

    def __init__(self, message: str = "stopping at the next chunk boundary") -> None:
        self.message = message
        self.signal: int | None = None
        self._previous: dict[int, object] = {}

    def __call__(self) -> bool:
        return self.signal is not None

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.signal is not None:  # the second signal: leave now, without a clean-up
            print("jaxgen: stopped at once; the last checkpoint is kept", file=sys.stderr)
            sys.stderr.flush()
            os._exit(128 + signum)
        self.signal = signum
        name = signal.Signals(signum).name
        print(f"jaxgen: {name}: {self.message} (again to quit at once)", file=sys.stderr)
        sys.stderr.flush()

    def __enter__(self) -> StopRequest:
        if threading.current_thread() is threading.main_thread():
            for signum in SIGNALS:
                self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        self._previous.clear()


class Interrupted(Exception):
    """A long run stopped on request (``StopRequest``) at a safe point, its progress kept."""


class TrainingInterrupted(Interrupted):
    """Training stopped on request after saving its progress; ``--resume`` continues it."""

    def __init__(self, chunks_done: int, env_steps: int, checkpoint_dir: str | None) -> None:
        self.chunks_done = chunks_done
        self.env_steps = env_steps
        self.checkpoint_dir = checkpoint_dir
        where = f"saved in {checkpoint_dir}" if checkpoint_dir else "no checkpoint folder"
        super().__init__(f"interrupted at {env_steps} env steps per seed ({where})")
