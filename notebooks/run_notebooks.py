"""Executes the notebooks top to bottom in a fresh kernel and stores their outputs in place.

python notebooks/run_notebooks.py            # JAXGEN_NOTEBOOK_SIZE=quick unless set
"""

import os
import sys
from pathlib import Path

import nbformat
from nbclient import NotebookClient

HERE = Path(__file__).resolve().parent


def execute(path: Path, size: str, timeout: int = 1800) -> nbformat.NotebookNode:
    nb = nbformat.read(path, as_version=4)
    os.environ["JAXGEN_NOTEBOOK_SIZE"] = size
    NotebookClient(
        nb, timeout=timeout, kernel_name="python3", resources={"metadata": {"path": str(HERE)}}
    ).execute()
    return nb


def main() -> None:
    size = os.environ.get("JAXGEN_NOTEBOOK_SIZE", "quick")
    names = sys.argv[1:] or sorted(p.name for p in HERE.glob("0*.ipynb"))
    for name in names:
        nb = execute(HERE / name, size)
        nbformat.write(nb, HERE / name)
        print("executed", name, "size", size)


if __name__ == "__main__":
    main()
