"""The peers the ``bench`` extra promises import on this install (fast; no benchmark runs).

A fresh ``pip install -e '.[bench]'`` must give every peer benchmark what it imports: jumanji
1.1 imports dm-tree's ``tree`` without declaring it, so a missing transitive dependency shows
up here by name instead of as a skipped peer in the benchmark output.
"""

from __future__ import annotations

import importlib
import re
from importlib import metadata

import pytest

from bench._common import PEER_MODULES, peer_unavailable

pytestmark = pytest.mark.peers  # every test here imports a speed peer


def _bench_extra() -> list[str]:
    """The distributions of the ``bench`` extra, from jaxgen's installed metadata."""
    names = []
    for req in metadata.requires("jaxgen") or []:
        if re.search(r"""extra\s*==\s*['"]bench['"]""", req):
            names.append(re.split(r"[<>=!~\[; ]", req, maxsplit=1)[0])
    return names


@pytest.mark.parametrize("distribution", _bench_extra())
def test_every_bench_distribution_is_installed(distribution: str) -> None:
    try:
        metadata.version(distribution)
    except metadata.PackageNotFoundError:
        pytest.fail(f"{distribution} (bench extra) is not installed: pip install -e '.[bench]'")


@pytest.mark.parametrize("peer", sorted(PEER_MODULES))
def test_every_peer_module_imports(peer: str) -> None:
    for module in PEER_MODULES[peer]:
        try:
            importlib.import_module(module)
        except ImportError as err:
            pytest.fail(f"peer {peer}: importing {module} failed: missing module {err.name!r}")
    assert peer_unavailable(peer) is None


def test_every_peer_is_in_the_bench_extra() -> None:
    assert set(PEER_MODULES) <= set(_bench_extra())
    assert "dm-tree" in _bench_extra()  # jumanji 1.1's undeclared dependency


def test_a_missing_module_is_reported_by_name(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(PEER_MODULES, "jumanji", ("jumanji", "no_such_module_xyz"))
    reason = peer_unavailable("jumanji")
    assert reason == "not measured: no_such_module_xyz not installed (pip install -e '.[bench]')"
