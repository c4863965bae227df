"""The package's layout rules that import-linter does not check: no module imports another
module's private name (``from jaxgen.x import _name``), and no import cycle (also checked by the
layers contract that ``scripts/test`` runs with ``lint-imports``)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "jaxgen"


def _imports(path: Path):
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("jaxgen"):
            yield node.module, [alias.name for alias in node.names], node.lineno


def test_no_module_imports_a_private_name_of_another_module() -> None:
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for module, names, line in _imports(path):
            private = [n for n in names if n.startswith("_") and not n.startswith("__")]
            if private:
                found.append(
                    f"{path.relative_to(PACKAGE.parent)}:{line}: from {module} import {private}"
                )
    assert not found, "\n".join(found)


def test_the_layers_contract_lists_every_subpackage() -> None:
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11

    contract = tomllib.loads((PACKAGE.parent / "pyproject.toml").read_text())["tool"][
        "importlinter"
    ]
    layers = {m.strip() for layer in contract["contracts"][0]["layers"] for m in layer.split("|")}
    modules = {
        f"jaxgen.{p.stem}" for p in PACKAGE.glob("*.py") if p.stem not in ("__init__", "__main__")
    }
    packages = {f"jaxgen.{p.parent.name}" for p in PACKAGE.glob("*/__init__.py")}
    assert modules | packages == layers, (modules | packages) ^ layers


def test_every_import_in_the_readme_and_docs_resolves() -> None:
    """The README's and docs/'s code blocks import names that exist (they moved with the layout)."""
    import importlib
    import re

    pages = [PACKAGE.parent / "README.md", *sorted((PACKAGE.parent / "docs").glob("*.md"))]
    text = "\n".join(page.read_text() for page in pages)
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    imports = [
        line.split("#")[0].strip()
        for block in blocks
        for line in block.splitlines()
        if line.startswith("from jaxgen") or line.startswith("import jaxgen")
    ]
    assert len(imports) >= 10, imports
    for line in imports:
        if line.startswith("import "):  # `import jaxgen` / `import jaxgen.x as y`
            importlib.import_module(line.removeprefix("import ").split(" as ")[0].strip())
            continue
        module, _, names = line.removeprefix("from ").partition(" import ")
        loaded = importlib.import_module(module)
        for name in (n.strip() for n in names.split(",") if n.strip()):
            if not hasattr(loaded, name):  # a submodule, e.g. `from jaxgen.env import render`
                importlib.import_module(f"{module}.{name}")


def test_nothing_points_outside_the_repository() -> None:
    """A user's clone has no ``../shared``: the protocol lives in docs/protocol.md."""
    import subprocess

    root = PACKAGE.parent
    tracked = subprocess.run(
        ["git", "ls-files"], cwd=root, capture_output=True, text=True, check=True
    ).stdout.split()
    suffixes = (".py", ".md", ".toml", ".ipynb", ".txt", ".cfg", ".yml", ".yaml")
    offenders = [
        name
        for name in tracked
        if name.endswith(suffixes)
        and name != "tests/test_layout.py"
        and "../shared" in (root / name).read_text(errors="replace")
    ]
    assert not offenders, offenders
    assert "## Seeds and statistics" in (root / "docs" / "protocol.md").read_text()


def _load_script(name: str):
    import importlib.util

    path = PACKAGE.parent / "scripts" / f"{name}.py"
    loaded = importlib.util.spec_from_file_location(f"_script_{name}", path)
    module = importlib.util.module_from_spec(loaded)
    loaded.loader.exec_module(module)
    return module


def test_the_results_indexes_list_every_result_and_are_current() -> None:
    """bench/results/README.md and studies/results/README.md describe every committed result and
    are what their script writes."""
    index = _load_script("results_index")
    assert set(index.FOLDERS) == {"bench/results", "studies/results"}
    every = [entry for entries, *_ in index.FOLDERS.values() for entry, _, _ in entries]
    assert len(every) == len(set(every)), "an entry is described twice (or in both folders)"
    for folder, (entries, *_) in index.FOLDERS.items():
        assert index.entries_on_disk(folder) == {entry for entry, _, _ in entries}, folder
        assert (PACKAGE.parent / folder / "README.md").read_text() == index.render(folder)
    assert index.main(["results_index", "--check"]) == 0


def test_each_results_folder_indexes_its_own_scripts_commands() -> None:
    """A studies/results entry is made by `python -m studies.NAME` and a bench/results entry by
    no study (the research studies left bench/ with their results)."""
    index = _load_script("results_index")
    studies = {p.stem for p in (PACKAGE.parent / "studies").glob("[!_]*.py")}
    for _, _, command in index.FOLDERS["studies/results"][0]:
        assert command.split()[:3] in (["python", "-m", f"studies.{s}"] for s in studies), command
    for _, _, command in index.FOLDERS["bench/results"][0]:
        assert "studies" not in command and not any(f"bench.{s}" in command for s in studies)


def test_every_results_path_the_readme_and_docs_cite_exists() -> None:
    """A results file named in the README or docs/ is committed (none was removed or moved under
    it)."""
    import re

    root = PACKAGE.parent
    pages = [root / "README.md", *sorted((root / "docs").glob("*.md"))]
    cited = {
        (page.name, match.rstrip("."))
        for page in pages
        for match in re.findall(r"(?:bench|studies)/results/[A-Za-z0-9_./-]+", page.read_text())
    }
    assert len(cited) >= 10, cited
    assert any(path.startswith("studies/") for _, path in cited), cited
    missing = sorted((page, path) for page, path in cited if not (root / path).exists())
    assert not missing, missing


def test_the_readme_is_a_front_door() -> None:
    """At most 250 lines, no commit-by-commit history: long material lives in docs/."""
    import re

    readme = (PACKAGE.parent / "README.md").read_text()
    assert len(readme.splitlines()) <= 250
    # Commit hashes appear only where a number names the commit that produced it (Table 1, the
    # two commands' timings), not as history.
    hashes = set(re.findall(r"\b[0-9a-f]{7}\b", readme))
    assert len(hashes) <= 4, hashes
    for page in ("usage", "api", "observations", "protocol", "results", "performance", "adapters"):
        assert f"docs/{page}.md" in readme, page


def test_import_jaxgen_stays_light() -> None:
    """``import jaxgen`` (the env API) does not import flax, rich, matplotlib or the study."""
    import subprocess
    import sys

    code = (
        "import sys, jaxgen; print(sorted({m.split('.')[0] for m in sys.modules"
        " if m.split('.')[0] in ('flax', 'rich', 'matplotlib')}"
        " | {m for m in sys.modules if m.startswith(('jaxgen.experiments', 'jaxgen.cli'))}))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True,
        cwd=PACKAGE.parent,
    ).stdout  # fmt: skip
    assert out.strip().splitlines()[-1] == "[]", out


def test_no_function_over_60_lines_without_a_reason() -> None:
    """``scripts/long_functions.py --max 60``: every function of jaxgen/ with more than 60 lines
    of its own code says why in its docstring ("longer than 60 lines: ...")."""
    import subprocess
    import sys

    script = PACKAGE.parent / "scripts" / "long_functions.py"
    run = subprocess.run(
        [sys.executable, str(script), "--top", "3", "--max", "60"], capture_output=True, text=True
    )
    assert run.returncode == 0, run.stdout + run.stderr
    assert "no function over 60 lines lacks" in run.stdout
