"""Every notebook runs top to bottom in a fresh kernel (in its "tiny" size), and the committed
copies carry outputs from a real run (the quickstart's greedy line is recomputed here)."""

import functools
import json
import os
from pathlib import Path

import pytest

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"
NAMES = ("01_quickstart.ipynb", "02_reproduce_table1.ipynb", "03_throughput.ipynb")


@functools.cache
def quickstart_greedy_line() -> str:
    """The quickstart's greedy-frontier line (it does not depend on the notebook's size),
    computed here with the library: 10x10, 3 agents, map key 1, rollout key 2, 60 steps."""
    import jax

    from jaxgen.baselines import greedy_frontier, make_rollout
    from jaxgen.env import GridCoverage

    env = GridCoverage(height=10, width=10, num_agents=3)
    params = env.default_params
    grid_map = env.map_generator(jax.random.key(1), params)
    rollout = jax.jit(make_rollout(env, greedy_frontier(env), num_steps=60))
    _, _, trace = rollout(jax.random.key(2), grid_map, params, None)
    return (
        f"greedy frontier: coverage {100 * float(trace.coverage[-1]):.1f}% after 60 steps,"
        f" {int(trace.collisions.sum())} blocked moves"
    )


def _texts(cells) -> list[str]:
    return [
        "".join(o.get("text", "")) for c in cells if c["cell_type"] == "code" for o in c["outputs"]
    ]


@pytest.mark.parametrize("name", NAMES)
def test_committed_notebook_has_outputs_and_no_errors(name):
    nb = json.loads((NOTEBOOKS / name).read_text())
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    assert code and all(c.get("execution_count") for c in code), "not executed"
    outputs = [o for c in code for o in c.get("outputs", [])]
    assert outputs and not [o for o in outputs if o.get("output_type") == "error"]
    if name == "01_quickstart.ipynb":  # one committed number, recomputed now
        line = quickstart_greedy_line()
        assert any(line in t for t in _texts(nb["cells"])), line


@pytest.mark.slow  # a fresh kernel per notebook (~3.5 min for the three)
@pytest.mark.parametrize("name", NAMES)
def test_notebook_runs_from_a_fresh_kernel(name, monkeypatch):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    monkeypatch.setenv("JAXGEN_NOTEBOOK_SIZE", "tiny")
    monkeypatch.setenv("PYTHONWARNINGS", os.environ.get("PYTHONWARNINGS", "ignore"))
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    client = nbclient.NotebookClient(
        nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(NOTEBOOKS)}}
    )
    client.execute()  # raises CellExecutionError, with the cell and traceback, on any error
    texts = _texts(nb.cells)
    assert any("size: tiny" in t for t in texts)
    if name == "01_quickstart.ipynb":  # the kernel's number equals the one computed here
        line = quickstart_greedy_line()
        assert any(line in t for t in texts), line
