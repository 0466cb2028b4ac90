"""Feature tables kept on disk between processes and runs, keyed by everything they are computed from.

A run computes the same tables in the scene server, in the launcher (for the result and the
recording) and again in every repeat, sweep or learned run of the scene. The key is a SHA-256 of the
scene's triangles and target set (after units and transform), the optics, the candidate positions,
the orientation threshold, the source of the geometry code and the versions of the libraries that
compute the answers, so a changed input or a changed engine never meets an old table. Each entry
carries the digest of its own bytes: a truncated or corrupt file is detected, removed and recomputed,
never used.

Where: ``$VANTAGE_CACHE`` if set, else ``$XDG_CACHE_HOME/vantage/tables`` (default
``~/.cache/vantage/tables``). ``VANTAGE_NO_CACHE=1`` (``--no-cache`` on the command line) bypasses it.
The folder is kept under ``VANTAGE_CACHE_MB`` megabytes (default 2048) by removing the least recently
used entries (down to 7/8 of it). A cache that cannot be written is skipped silently: it only ever saves time.
"""
from __future__ import annotations

import hashlib
import os
import tempfile
from functools import lru_cache
from importlib import metadata
from pathlib import Path

import numpy as np

from scene.feature_table import FeatureTable

DIGEST_BYTES = 32
DEFAULT_LIMIT_MB = 2048
_believed_bytes: dict[Path, int] = {}
"""folder -> the bytes in it at this process's last scan, plus what it has written since."""
_ENGINE = ("numpy", "numba", "embreex", "trimesh")
TABLE = ".table"


def cache_folder() -> Path | None:
    """The cache folder in force, or None when caching is off."""
    if os.environ.get("VANTAGE_NO_CACHE", "") not in ("", "0"):
        return None
    if os.environ.get("VANTAGE_CACHE"):
        return Path(os.environ["VANTAGE_CACHE"])
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "vantage" / "tables"


@lru_cache(maxsize=1)
def _engine_fingerprint() -> bytes:
    """The geometry code (every scene/ module) and the versions of the libraries it calls."""
    digest = hashlib.sha256()
    for path in sorted(Path(__file__).resolve().parent.glob("*.py")):
        digest.update(path.name.encode() + b"\0" + path.read_bytes())
    for name in _ENGINE:
        try:
            digest.update(f"{name}={metadata.version(name)}".encode())
        except metadata.PackageNotFoundError:
            digest.update(f"{name}=?".encode())
    return digest.digest()


def table_key(parts: list, prefix: "hashlib._Hash | None" = None) -> str:
    """SHA-256 hex of ``parts`` (arrays by dtype, shape and bytes; bytes as they are; anything else by
    repr) and the engine; after a :func:`key_prefix`'s parts, if given (the same key as all the parts in
    one list)."""
    digest = key_prefix([]) if prefix is None else prefix.copy()
    _add(digest, parts)
    return digest.hexdigest()


def key_prefix(parts: list) -> "hashlib._Hash":
    """The digest of the engine and of ``parts``, the first parts of keys to come: what every camera
    entry's key shares (the scene, its targets) hashed once, not once an entry (at 1,024 entries that was
    most of a cached plant's start)."""
    digest = hashlib.sha256(_engine_fingerprint())
    _add(digest, parts)
    return digest


def _add(digest, parts: list) -> None:
    for part in parts:
        if isinstance(part, bytes):
            digest.update(part)  # its repr would be a copy four times the size
        elif isinstance(part, np.ndarray):
            array = np.ascontiguousarray(part)
            digest.update(f"{array.dtype.str}{array.shape}".encode() + array.tobytes())
        else:
            digest.update(repr(part).encode())
        digest.update(b"\x1f")


class TableCache:
    """Feature tables (and other results of their arithmetic: planning/optimum.py's certified bounds) by
    key in one folder; every failure to read or write is a miss, never an error."""

    def __init__(self, folder: Path, limit_bytes: int | None = None):
        self.folder = folder
        self.limit_bytes = limit_bytes if limit_bytes is not None else _limit_from_env()

    @classmethod
    def in_force(cls) -> "TableCache | None":
        folder = cache_folder()
        return None if folder is None else cls(folder)

    def _path(self, key: str, suffix: str = TABLE) -> Path:
        return self.folder / f"{key}{suffix}"

    def get(self, key: str) -> FeatureTable | None:
        payload = self.get_bytes(key)
        if payload is None:
            return None
        try:
            return FeatureTable.from_bytes(payload)
        except (ValueError, KeyError, OSError):
            _unlink(self._path(key))  # foreign: recomputed by the caller
            return None

    def put(self, key: str, table: FeatureTable) -> None:
        self.put_bytes(key, table.to_bytes())

    def get_bytes(self, key: str, suffix: str = TABLE) -> bytes | None:
        """The payload stored under ``key`` (a ``suffix`` names what kind of thing it is), or None."""
        path = self._path(key, suffix)
        try:
            data = path.read_bytes()
        except OSError:
            return None
        payload = data[DIGEST_BYTES:]
        if len(data) <= DIGEST_BYTES or hashlib.sha256(payload).digest() != data[:DIGEST_BYTES]:
            _unlink(path)  # truncated or corrupt: recomputed by the caller
            return None
        try:
            os.utime(path)  # recently used: kept longest
        except OSError:
            pass  # another process trimmed it since: the payload read is as good
        return payload

    def put_bytes(self, key: str, payload: bytes, suffix: str = TABLE) -> None:
        partial = None
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            handle, partial = tempfile.mkstemp(dir=self.folder, prefix=".", suffix=".partial")
            with os.fdopen(handle, "wb") as stream:
                stream.write(hashlib.sha256(payload).digest() + payload)
            os.replace(partial, self._path(key, suffix))
            partial = None
            self._trim_if_full(DIGEST_BYTES + len(payload))
        except OSError:
            if partial is not None:  # a full disk: what was written of it goes
                _unlink(Path(partial))

    def _trim_if_full(self, written: int) -> None:
        """Trim when the bytes this process believes are in the folder pass the limit (a scan of every
        entry at every write was 12 M stat calls for a 10,000-camera plant's 2,500 tables); then down to
        7/8 of it, so a folder at its limit is scanned once an eighth of it written, not at every write.
        Other processes' writes are seen at the next scan; each trims at its own."""
        believed = _believed_bytes.get(self.folder)
        if believed is not None and believed + written <= self.limit_bytes:
            _believed_bytes[self.folder] = believed + written
            return
        _believed_bytes[self.folder] = self._trim()

    def _trim(self) -> int:
        """Remove the least recently used entries while the folder holds more than the limit, down to
        7/8 of it; the bytes left."""
        entries = []
        for path in self.folder.glob("[!.]*"):  # not the partial files of writers under way
            try:
                status = path.stat()
            except OSError:
                continue
            entries.append((status.st_mtime, status.st_size, path))
        total = sum(size for _, size, _ in entries)
        if total <= self.limit_bytes:
            return total
        for _, size, path in sorted(entries, key=lambda entry: entry[0]):
            if total <= self.limit_bytes - self.limit_bytes // 8:
                break
            _unlink(path)
            total -= size
        return total


def _unlink(path: Path) -> None:
    """Remove ``path`` if it can be: one that another process removed first, or in a folder that no longer
    takes changes, is left to it."""
    try:
        path.unlink(missing_ok=True)
    except OSError:
        pass


def _limit_from_env() -> int:
    try:
        return int(float(os.environ.get("VANTAGE_CACHE_MB", DEFAULT_LIMIT_MB)) * 2**20)
    except ValueError:
        return DEFAULT_LIMIT_MB * 2**20
