"""A disk cache of what wbr derives from a robot's files before it can solve: its collision model.

Building the convex-hull collision model (``wbr.robot.model.load_robot``) reads every collision
mesh (and the visual meshes of ``collision_from_visual`` links), takes their convex hulls and
tests every link pair in the nominal pose: seconds on G1, the same result every time for the
same inputs. An entry is keyed by a SHA-256 over everything the result derives from (the
caller lists it: file contents, not names or times, and the source of the modules that derive
it, ``source_parts``), so a changed input or a changed algorithm is a miss, never a stale hit.
The solver's own collision model (capsules, body hulls, ground; ``wbr.solve.collision_model``)
is cached the same way, keyed on the robot's collision-model key and its own inputs.

Where: ``$WBR_CACHE_DIR``, else ``$XDG_CACHE_HOME/wbr``, else ``~/.cache/wbr``;
``WBR_CACHE_DIR=off`` disables the cache (every model is built). Clearing it is deleting that
directory. An entry is a numpy ``.npz`` (read with ``allow_pickle=False``) holding the
library's own binary serialisation of the object (pinocchio's ``saveToBinary``: exact, so a
loaded model gives bit-identical results), its SHA-256, the key and ``FORMAT_VERSION``; it is
written atomically (temporary file, then rename). An entry that cannot be read, or whose key,
format or checksum does not match, is logged and rebuilt: the cache is never fatal.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from wbr.robot.typing import GeometryModel

log = logging.getLogger(__name__)

#: Environment variable naming the cache directory (or ``off``).
CACHE_ENV = "WBR_CACHE_DIR"
#: The value of ``CACHE_ENV`` that disables the cache.
DISABLED = "off"
#: Bumped whenever what an entry holds, or how it is derived, changes: older entries then miss.
FORMAT_VERSION = 1
#: Prefix of the caller's arrays in an entry (beside ``meta`` and ``payload``).
_ARRAY = "array_"


def cache_dir() -> Path | None:
    """The cache directory (not created here), or None when ``WBR_CACHE_DIR=off``."""
    env = os.environ.get(CACHE_ENV, "")
    if env.strip().lower() == DISABLED:
        return None
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    return (Path(xdg).expanduser() if xdg else Path.home() / ".cache") / "wbr"


def digest(parts: Iterable[tuple[str, bytes]]) -> str:
    """SHA-256 (hex) over labelled byte strings, each length-prefixed (no two lists collide),
    with ``FORMAT_VERSION`` first."""
    h = hashlib.sha256(f"wbr-cache {FORMAT_VERSION}\n".encode())
    for label, data in parts:
        head = label.encode()
        h.update(len(head).to_bytes(8, "little") + head + len(data).to_bytes(8, "little"))
        h.update(data)
    return h.hexdigest()


def source_parts(*modules: ModuleType) -> list[tuple[str, bytes]]:
    """Key parts for the source code of ``modules`` (what derives an entry): editing one misses."""
    parts = []
    for module in modules:
        path = Path(str(module.__file__))
        parts.append(("source " + module.__name__, path.read_bytes()))
    return parts


def entry_path(kind: str, name: str, key: str) -> Path | None:
    """Where the entry ``kind``/``name`` with ``key`` lives (None: the cache is disabled)."""
    root = cache_dir()
    return None if root is None else root / kind / f"{name}-{key}.npz"


def load_geometry(kind: str, name: str, key: str) -> GeometryModel | None:
    """The GeometryModel stored under ``key``, or None (disabled, absent, or unusable: logged)."""
    entry = load_entry(kind, name, key)
    return None if entry is None else entry[0]


def save_geometry(kind: str, name: str, key: str, geom: GeometryModel) -> None:
    """Store ``geom`` under ``key`` (nothing when disabled; a failed write is logged, not raised)."""
    save_entry(kind, name, key, geom, {})


def load_entry(kind: str, name: str, key: str) -> tuple[GeometryModel, dict[str, NDArray]] | None:
    """The GeometryModel and the named arrays stored under ``key``, or None (disabled, absent, or
    unusable: logged)."""
    import pinocchio as pin

    path = entry_path(kind, name, key)
    if path is None or not path.is_file():
        return None
    # Our own file, but anything wrong with it (truncated, edited, another format) means
    # rebuilding, never failing: every failure below falls back to the build.
    try:
        with np.load(path, allow_pickle=False) as npz:
            meta = json.loads(bytes(npz["meta"]).decode())
            payload = bytes(npz["payload"])
            arrays = {k[len(_ARRAY) :]: npz[k] for k in npz.files if k.startswith(_ARRAY)}
        expected = {"format": FORMAT_VERSION, "key": key, "sha256": _checksum(payload, arrays)}
        found = {k: meta.get(k) for k in expected}
        if found != expected:
            raise ValueError(f"expected {expected}, found {found}")
        geom = pin.GeometryModel()
        with _scratch_file() as tmp:
            tmp.write_bytes(payload)
            geom.loadFromBinary(str(tmp))
    except Exception as exc:  # noqa: BLE001  (see above)
        log.warning("cache entry %s is unusable (%s): rebuilding it", path, exc)
        return None
    log.debug("cache hit: %s", path)
    return geom, arrays


def save_entry(kind: str, name: str, key: str, geom: GeometryModel, arrays: dict[str, NDArray]) -> None:
    """Store ``geom`` and the named ``arrays`` (numeric, no objects) under ``key`` (nothing when
    disabled; a failed write is logged, not raised)."""
    from wbr.io.atomic import atomic_open

    path = entry_path(kind, name, key)
    if path is None:
        return
    try:
        with _scratch_file() as tmp:
            geom.saveToBinary(str(tmp))
            payload = tmp.read_bytes()
        arrays = {k: np.asarray(v) for k, v in arrays.items()}
        meta = {"format": FORMAT_VERSION, "key": key, "sha256": _checksum(payload, arrays)}
        contents: dict[str, Any] = {
            "meta": np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
            "payload": np.frombuffer(payload, dtype=np.uint8),
        }
        contents.update({_ARRAY + k: v for k, v in arrays.items()})
        with atomic_open(path, "wb") as fh:
            np.savez(fh, **contents)
    except (OSError, RuntimeError) as exc:  # unwritable, or a shape pinocchio cannot serialise
        log.warning("could not write the cache entry %s (%s); set %s=%s to disable the cache", path, exc, CACHE_ENV, DISABLED)
        return
    log.debug("cache entry written: %s", path)


def _checksum(payload: bytes, arrays: dict[str, NDArray]) -> str:
    """SHA-256 of an entry's contents: the serialised object and every array (name, type, shape, bytes)."""
    return digest([("payload", payload)] + [
        (f"{k} {v.dtype.str} {v.shape}", np.ascontiguousarray(v).tobytes()) for k, v in sorted(arrays.items())
    ])


@contextlib.contextmanager
def _scratch_file() -> Iterator[Path]:
    """A temporary file path (pinocchio serialises to and from files), removed afterwards."""
    fd, name = tempfile.mkstemp(prefix="wbr-cache-", suffix=".bin")
    os.close(fd)
    try:
        yield Path(name)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(name)
