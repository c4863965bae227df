"""Held-out map sets: generation from a disjoint key stream, ``.npz`` storage, SHA-256, caching.

Keys: map ``i`` of a held-out set is ``generator(fold_in(heldout_key(seed), i), params)``, so the
first ``m`` maps of a set of ``N`` are the set of ``m`` (prefix-stable). The key streams
(``train_key``, ``heldout_key`` and their tags) live in ``jaxgen.keys``.

A map set stores the generator's raw output (obstacles and optional start marks); the env applies
start placement and reachability repair at reset, so one set serves every agent count. Files are
written with fixed zip timestamps and no compression, so the same maps and metadata always give
the same bytes and therefore the same SHA-256: the hash printed next to a result identifies the
exact maps, and rebuilding a set on another machine reproduces it.
"""

from __future__ import annotations

import functools
import hashlib
import io
import json
import os
import re
import zipfile
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxgen._io import atomic_write_bytes
from jaxgen._version import __version__ as jaxgen_version
from jaxgen.env.maps import MapGenerator, from_ascii, make_generator
from jaxgen.env.types import EnvParams, GridMap
from jaxgen.keys import EVAL_STREAM, STREAMS, VALID_STREAM, stream_key

FORMAT_VERSION = 1
# The protocol's default held-out set: paper family, 10x10, density 0.2, 1000 maps.
DEFAULT_HELDOUT = {
    "family": "random",
    "height": 10,
    "width": 10,
    "density": 0.2,
    "seed": 0,
    "num_maps": 1000,
}
DEFAULT_CACHE_DIR = Path(os.environ.get("JAXGEN_CACHE_DIR", "~/.cache/jaxgen")).expanduser()

_ZIP_DATE = (1980, 1, 1, 0, 0, 0)  # fixed timestamp: identical content -> identical bytes
_ARRAYS = ("obstacles", "starts")


def _check_count(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


def make_map_set(
    key: jax.Array, generator: MapGenerator, params: EnvParams, num_maps: int
) -> GridMap:
    """Draws ``num_maps`` maps in one vmapped call; map ``i`` uses ``fold_in(key, i)``.

    Args:
      key: root key of the set, e.g. ``heldout_key(seed)``.
      generator: ``generator(key, params) -> GridMap``.
      params: environment parameters (the generator reads ``obstacle_density``).
      num_maps: N.

    Returns:
      GridMap with obstacles and starts of shape (N, H, W), bool.
    """
    num_maps = _check_count("num_maps", num_maps)
    indices = jnp.arange(num_maps, dtype=jnp.uint32)
    return _draw_fn(generator)(key, indices, params)


@functools.lru_cache(maxsize=16)
def _draw_fn(generator: MapGenerator):
    """jit(vmap(key, index, params -> map i)), cached per generator so new keys do not recompile."""

    def draw(key: jax.Array, index: jax.Array, params: EnvParams) -> GridMap:
        return generator(jax.random.fold_in(key, index), params)

    return jax.jit(jax.vmap(draw, in_axes=(None, 0, None)))


def _npy_bytes(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, np.ascontiguousarray(array), allow_pickle=False)
    return buffer.getvalue()


def serialize_map_set(maps: GridMap, meta: dict[str, Any]) -> bytes:
    """The ``.npz`` bytes of a map set (deterministic: same maps and meta -> same bytes)."""
    obstacles = np.asarray(maps.obstacles, bool)
    starts = np.asarray(maps.starts, bool)
    if obstacles.ndim != 3 or starts.shape != obstacles.shape:
        raise ValueError(
            "maps must have obstacles and starts of one shape (N, H, W), got"
            f" {obstacles.shape} and {starts.shape}"
        )
    num_maps, height, width = obstacles.shape
    meta = dict(meta)
    meta.update(num_maps=num_maps, height=height, width=width, format_version=FORMAT_VERSION)
    meta.setdefault("jaxgen_version", jaxgen_version)
    meta_json = json.dumps(meta, sort_keys=True, allow_nan=False)
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_STORED) as archive:
        for name, array in (
            ("obstacles", obstacles),
            ("starts", starts),
            ("meta", np.array(meta_json)),
        ):
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_DATE)
            info.external_attr = 0o644 << 16
            archive.writestr(info, _npy_bytes(array))
    return buffer.getvalue()


def save_map_set(path: str | os.PathLike, maps: GridMap, meta: dict[str, Any]) -> str:
    """Writes a map set to ``path`` (``.npz``, atomically) and returns its SHA-256 (hex).

    Args:
      path: destination file.
      maps: GridMap with arrays of shape (N, H, W).
      meta: JSON-serialisable metadata (family, density, seed, ...); ``num_maps``, ``height``,
        ``width``, ``format_version`` and ``jaxgen_version`` are filled in from the arrays.
    """
    data = serialize_map_set(maps, meta)
    atomic_write_bytes(path, data)
    return hashlib.sha256(data).hexdigest()


def map_set_sha256(path: str | os.PathLike) -> str:
    """SHA-256 (hex) of the file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _parse_map_set(data: bytes, path: Path) -> tuple[GridMap, dict[str, Any]]:
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as archive:
            missing = {*_ARRAYS, "meta"} - set(archive.files)
            if missing:
                raise ValueError(f"missing arrays {sorted(missing)}")
            obstacles = archive["obstacles"]
            starts = archive["starts"]
            meta = json.loads(archive["meta"].item())
    except (OSError, ValueError, zipfile.BadZipFile, json.JSONDecodeError, KeyError) as error:
        raise ValueError(f"map set {path} is unreadable or corrupted: {error}") from error
    if obstacles.dtype != bool or starts.dtype != bool:
        raise ValueError(
            f"map set {path}: arrays must be bool, got {obstacles.dtype} and {starts.dtype}"
        )
    if obstacles.ndim != 3 or starts.shape != obstacles.shape:
        raise ValueError(
            f"map set {path}: obstacles and starts must share one shape (N, H, W), got"
            f" {obstacles.shape} and {starts.shape}"
        )
    expected = (meta.get("num_maps"), meta.get("height"), meta.get("width"))
    if tuple(obstacles.shape) != expected:
        raise ValueError(
            f"map set {path}: arrays have shape {obstacles.shape}, metadata says"
            f" (num_maps, height, width) = {expected}"
        )
    maps = GridMap(obstacles=jnp.asarray(obstacles), starts=jnp.asarray(starts))
    return maps, meta


def load_map_set(
    path: str | os.PathLike, expected_sha256: str | None = None
) -> tuple[GridMap, dict[str, Any], str]:
    """Reads and verifies a map set written by ``save_map_set``.

    The file is read once; the hash and the arrays come from the same bytes.

    Args:
      path: the ``.npz`` file.
      expected_sha256: if given, the file's SHA-256 must equal it.

    Returns:
      (maps with arrays (N, H, W), metadata dict, SHA-256 hex of the file).

    Raises:
      ValueError: hash mismatch, unreadable file, missing arrays, or arrays whose shape or dtype
        disagrees with the metadata.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as error:
        raise ValueError(f"cannot read map set {path}: {error}") from error
    sha256 = hashlib.sha256(data).hexdigest()
    if expected_sha256 is not None and sha256 != expected_sha256.strip().lower():
        raise ValueError(
            f"map set {path} has SHA-256 {sha256}, expected {expected_sha256.strip().lower()}:"
            " the file was modified or corrupted"
        )
    maps, meta = _parse_map_set(data, path)
    return maps, meta, sha256


def map_set_name(
    family: str,
    height: int,
    width: int,
    density: float,
    seed: int,
    num_maps: int,
    num_agents: int | None = None,
    stream: str = "heldout",
) -> str:
    """File stem of a cached set, e.g. ``random_10x10_d0.2_s0_N1000`` (held-out) or
    ``validation_random_10x10_d0.2_s0_N200``."""
    agents = "" if num_agents is None else f"_n{num_agents}"
    prefix = "" if stream == "heldout" else f"{stream}_"
    return f"{prefix}{family}_{height}x{width}_d{float(density):g}{agents}_s{seed}_N{num_maps}"


def _sidecar_hash(path: Path) -> str:
    text = path.read_text().strip()
    digest = text.split()[0].lower() if text else ""
    if not re.fullmatch(r"[0-9a-f]{64}", digest):
        raise ValueError(f"sidecar {path} does not hold a SHA-256 hex digest: {text[:80]!r}")
    return digest


def family_generator(
    family: str, height: int, width: int, num_agents: int | None = None
) -> MapGenerator:
    """The generator of a map family (``random``, ``maze``, ``rooms``), one object per config.

    Training code should draw its maps from this generator with keys from ``train_key(seed)``.
    ``num_agents`` sets the paper family's ``min_reachable_cells`` (None: 1). The object is cached,
    so repeated ``make_map_set`` calls reuse one compilation.
    """
    if family == "random" and num_agents is not None:
        min_cells = _check_count("num_agents", num_agents)
    else:
        min_cells = None
    return _generator(family, int(height), int(width), min_cells)


@functools.lru_cache(maxsize=16)
def _generator(family: str, height: int, width: int, min_cells: int | None) -> MapGenerator:
    kwargs = {} if min_cells is None else {"min_reachable_cells": min_cells}
    return make_generator(family, height, width, **kwargs)


def build_map_set(
    family: str,
    height: int,
    width: int,
    density: float,
    seed: int,
    num_maps: int,
    num_agents: int | None = None,
    stream: str = "heldout",
) -> tuple[GridMap, dict[str, Any]]:
    """Draws a held-out set from ``heldout_key(seed)`` (or, ``stream="validation"``, a
    validation set from ``validation_key(seed)``) and returns (maps, metadata).

    ``num_agents`` (optional) is passed to the paper family as ``min_reachable_cells`` (the env's
    default generator does the same); None means 1, which serves every agent count on 10x10.
    """
    num_maps = _check_count("num_maps", num_maps)
    if stream not in STREAMS:
        raise ValueError(f"stream must be one of {STREAMS}, got {stream!r}")
    if not 0.0 <= float(density) < 1.0:
        raise ValueError(f"density must be in [0, 1), got {density!r}")
    generator = family_generator(family, height, width, num_agents)
    params = EnvParams(obstacle_density=float(density))
    maps = make_map_set(stream_key(stream, seed), generator, params, num_maps)
    meta = {
        "family": family,
        "height": int(height),
        "width": int(width),
        "density": float(density),
        "num_agents": None if num_agents is None else int(num_agents),
        "seed": int(seed),
        "num_maps": num_maps,
        "stream": "eval" if stream == "heldout" else stream,
        "stream_tag": EVAL_STREAM if stream == "heldout" else VALID_STREAM,
        "jaxgen_version": jaxgen_version,
    }
    return maps, meta


def cached_map_set(
    cache_dir: str | os.PathLike,
    family: str = DEFAULT_HELDOUT["family"],
    height: int = DEFAULT_HELDOUT["height"],
    width: int = DEFAULT_HELDOUT["width"],
    density: float = DEFAULT_HELDOUT["density"],
    num_agents: int | None = None,
    seed: int = DEFAULT_HELDOUT["seed"],
    num_maps: int = DEFAULT_HELDOUT["num_maps"],
    stream: str = "heldout",
) -> tuple[GridMap, dict[str, Any], str]:
    """Loads a held-out set from ``cache_dir``, building it on first use.

    Files: ``<name>.npz`` and the sidecar ``<name>.sha256`` (``sha256sum`` format), where
    ``<name>`` is ``map_set_name(...)``. On first use the sidecar is written before the set, so an
    interrupted build leaves a sidecar that the next build must reproduce. The defaults are the
    protocol's held-out set (paper family, 10x10, density 0.2, 1000 maps, seed 0).

    Returns:
      (maps (N, H, W), metadata, SHA-256 hex).

    Raises:
      ValueError: the cached ``.npz`` is unreadable, its hash differs from the sidecar, the
        sidecar is missing, its metadata or array shapes differ from the request, or a rebuild
        does not reproduce an existing sidecar's hash. The cached file is never overwritten.
    """
    cache_dir = Path(cache_dir)
    name = map_set_name(family, height, width, density, seed, num_maps, num_agents, stream)
    path = cache_dir / f"{name}.npz"
    sidecar = cache_dir / f"{name}.sha256"
    if path.exists():
        if not sidecar.exists():
            raise ValueError(
                f"cached map set {path} has no sidecar {sidecar.name}; it cannot be verified."
                " Delete the .npz to rebuild it."
            )
        expected = _sidecar_hash(sidecar)
        try:
            maps, meta, sha256 = load_map_set(path, expected_sha256=expected)
        except ValueError as error:
            raise ValueError(
                f"cached map set {path} failed verification ({error}). It is not reused or"
                " overwritten; delete it and its sidecar to rebuild."
            ) from error
        _check_identity(
            path, meta, family, height, width, density, num_agents, seed, num_maps, stream
        )
        return maps, meta, sha256

    maps, meta = build_map_set(family, height, width, density, seed, num_maps, num_agents, stream)
    data = serialize_map_set(maps, meta)
    sha256 = hashlib.sha256(data).hexdigest()
    if sidecar.exists():
        expected = _sidecar_hash(sidecar)
        if expected != sha256:
            raise ValueError(
                f"rebuilding {path.name} gives SHA-256 {sha256}, but the sidecar {sidecar} records"
                f" {expected}: the generator or JAX's PRNG changed. Not overwriting."
            )
    else:
        atomic_write_bytes(sidecar, f"{sha256}  {path.name}\n".encode())
    atomic_write_bytes(path, data)
    maps, meta = _parse_map_set(data, path)
    return maps, meta, sha256


def _check_identity(path: Path, meta: dict[str, Any], *values: Any) -> None:
    family, height, width, density, num_agents, seed, num_maps, stream = values
    wanted = {
        "stream": "eval" if stream == "heldout" else stream,
        "family": family,
        "height": int(height),
        "width": int(width),
        "density": float(density),
        "num_agents": None if num_agents is None else int(num_agents),
        "seed": int(seed),
        "num_maps": int(num_maps),
    }
    wrong = {k: (meta.get(k), v) for k, v in wanted.items() if meta.get(k) != v}
    if wrong:
        details = ", ".join(
            f"{k}: file {got!r} != requested {want!r}" for k, (got, want) in wrong.items()
        )
        raise ValueError(f"cached map set {path} does not match the request ({details})")


def default_heldout_set(
    cache_dir: str | os.PathLike | None = None,
) -> tuple[GridMap, dict[str, Any], str]:
    """The protocol's default held-out set (``DEFAULT_HELDOUT``), cached in ``cache_dir``.

    ``cache_dir`` defaults to ``$JAXGEN_CACHE_DIR/mapsets`` (``~/.cache/jaxgen/mapsets``).
    """
    cache_dir = DEFAULT_CACHE_DIR / "mapsets" if cache_dir is None else Path(cache_dir)
    return cached_map_set(cache_dir, **DEFAULT_HELDOUT)


def load_map_file(path: str | os.PathLike) -> tuple[GridMap, dict[str, Any], str]:
    """Your own maps: a ``.npz`` map set (``save_map_set``) or a text file of ASCII maps
    (``jaxgen.env.from_ascii``: ``#`` obstacle, ``.`` free, ``S`` start) separated by blank lines.

    Returns:
      (maps with arrays (N, H, W), metadata, SHA-256 of the file).

    Raises:
      ValueError: one line naming the file, the map (index and first line) and the problem: an
        unreadable file, a malformed map, maps of different sizes, or no map at all.
    """
    path = Path(path)
    if path.suffix == ".npz":
        return load_map_set(path)
    try:
        data = path.read_bytes()
        text = data.decode("utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise ValueError(f"cannot read map file {path}: {error}") from None
    blocks: list[tuple[int, list[str]]] = []  # (first line number, lines) per map
    current: list[str] | None = None
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            current = None  # a blank line closes the map
        elif current is None:
            current = [line]
            blocks.append((number, current))
        else:
            current.append(line)
    if not blocks:
        raise ValueError(f"map file {path} holds no map (ASCII maps separated by blank lines)")
    maps = []
    for index, (first, lines) in enumerate(blocks):
        try:
            grid_map = from_ascii("\n".join(lines))
        except ValueError as error:
            raise ValueError(f"map file {path}: map {index} (line {first}): {error}") from None
        shape, expected = grid_map.obstacles.shape, maps[0].obstacles.shape if maps else None
        if expected is not None and shape != expected:
            raise ValueError(
                f"map file {path}: map {index} (line {first}) is {shape[0]}x{shape[1]}, map 0 is"
                f" {expected[0]}x{expected[1]}; one file holds maps of one size"
            )
        maps.append(grid_map)
    stacked = GridMap(
        obstacles=jnp.stack([m.obstacles for m in maps]),
        starts=jnp.stack([m.starts for m in maps]),
    )
    height, width = (int(x) for x in stacked.obstacles.shape[1:])
    meta = {"source": str(path), "format": "ascii", "num_maps": len(maps), "height": height,
            "width": width}  # fmt: skip
    return stacked, meta, hashlib.sha256(data).hexdigest()
