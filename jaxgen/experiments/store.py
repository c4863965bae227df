"""A resumable store of finished pieces: one ``.npz`` per piece in a folder.

``PieceStore(folder, classes)`` keeps each finished piece of a long run (an evaluation, a GA
stage, a training result) as ``folder/<name>.npz`` (``jaxgen._io.save_tree``: arrays plus a
JSON structure, written atomically), so an interrupted run resumes where it stopped. Never a
pickle: resuming a results folder received from someone else must not run code, so a piece
rebuilds only the dataclasses named in ``classes`` (``jaxgen._io.load_tree``). ``*.pkl``
pieces of older versions are not read (those pieces are recomputed).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from jaxgen._io import load_tree, save_tree


class PieceStore:
    """Finished pieces in ``folder`` (created if missing), rebuilt from ``classes``
    (qualified name -> dataclass)."""

    def __init__(self, folder: str | Path, classes: Mapping[str, type]):
        self.dir = Path(folder)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.classes = dict(classes)

    def path(self, name: str) -> Path:
        return self.dir / f"{name}.npz"

    def get(self, name: str) -> Any:
        """The stored piece ``name``, or None if it is not there."""
        path = self.path(name)
        if not path.exists():
            return None
        return load_tree(path, self.classes)

    def put(self, name: str, value: Any) -> Any:
        """Stores ``value`` as piece ``name`` (atomically) and returns it."""
        save_tree(self.path(name), value)
        return value
