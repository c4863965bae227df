#!/usr/bin/env python3
"""Checks that a built documentation site documents every public name of jaxgen.

    .venv/bin/python scripts/check_api_pages.py docs/_build/html/objects.inv

Public names: ``__all__`` of ``jaxgen`` and of each public subpackage, and the public functions and
classes of the public modules without ``__all__``. A name counts as documented where the site's
inventory has it under the module that defines it or under the package that re-exports it.
Exit code 1 lists what is missing.
"""

from __future__ import annotations

import importlib
import inspect
import sys
from pathlib import Path

from sphinx.util.inventory import InventoryFile

# The modules whose names are the public API (the CLI is documented by its --help).
PUBLIC_MODULES = (
    "jaxgen", "jaxgen.env", "jaxgen.env.render", "jaxgen.policy", "jaxgen.keys",
    "jaxgen.baselines", "jaxgen.ga", "jaxgen.dqn", "jaxgen.evaluate", "jaxgen.experiments",
    "jaxgen.distributed", "jaxgen.testing", "jaxgen.config", "jaxgen.adapters.gymnasium_env",
    "jaxgen.adapters.pettingzoo_env", "jaxgen.adapters.jumanji_env",
    "jaxgen.adapters.jaxmarl_env", "jaxgen.adapters.gymnax_env",
)  # fmt: skip


def public_names(module_name: str) -> dict[str, object]:
    module = importlib.import_module(module_name)
    names = getattr(module, "__all__", None)
    if names is None:
        names = [
            n for n, v in vars(module).items()
            if not n.startswith("_") and (inspect.isfunction(v) or inspect.isclass(v))
            and getattr(v, "__module__", None) == module_name
        ]  # fmt: skip
    return {n: getattr(module, n) for n in names if n != "__version__"}


def main(argv: list[str]) -> int:
    if len(argv) != 2 or not Path(argv[1]).is_file():
        print("usage: check_api_pages.py docs/_build/html/objects.inv", file=sys.stderr)
        return 2
    with open(argv[1], "rb") as f:
        inventory = InventoryFile.load(f, "", lambda base, uri: uri)
    documented = {
        name for kind, items in inventory.items() if kind.startswith("py:") for name in items
    }
    missing = []
    for module_name in PUBLIC_MODULES:
        for name, value in public_names(module_name).items():
            defined_in = getattr(value, "__module__", None) or module_name
            candidates = {f"{module_name}.{name}", f"{defined_in}.{name}"}
            # a re-export of the top-level package is documented under jaxgen.env
            if module_name == "jaxgen":
                candidates.add(f"jaxgen.env.{name}")
            if not candidates & documented:
                missing.append(f"{module_name}.{name}")
    if missing:
        print(f"check_api_pages: {len(missing)} public names without an API page: {', '.join(missing)}",
              file=sys.stderr)  # fmt: skip
        return 1
    print(f"check_api_pages: {len(documented)} documented objects; every public name has a page")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
