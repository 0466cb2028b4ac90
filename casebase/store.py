"""One SQLite case base per agent (``<dir>/<agent id>.sqlite``), with a schema version.

A file that is corrupt, not a Vantage case base, or of a newer schema is moved aside with a warning,
and the agent starts with an empty case base: never a crash, never a silently wrong match.
"""
from __future__ import annotations

import json
import logging
import sqlite3
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scene.errors import InputError
from scene.signature import Signature

log = logging.getLogger(__name__)

SCHEMA_VERSION = 3
"""1: one camera's solution; 2: also the whole final arrangement; 3: also the run's coverage and
negotiation messages, and the messages saved when the case was last recalled (older files are
upgraded in place)."""
UPGRADES = {"1": "ALTER TABLE cases ADD COLUMN arrangement TEXT NOT NULL DEFAULT '[]'",
            "2": "ALTER TABLE cases ADD COLUMN coverage REAL; ALTER TABLE cases ADD COLUMN messages INTEGER;"
                 " ALTER TABLE cases ADD COLUMN recalled REAL; ALTER TABLE cases ADD COLUMN saved INTEGER"}
"""The statements that take a file of schema version k to k + 1."""
KIND = "vantage-casebase"


@dataclass(frozen=True)
class Case:
    signature: Signature
    position: tuple[float, float, float]
    """The agent's final camera position, metres."""
    target: str
    utility: float
    arrangement: tuple[tuple[str, tuple[float, float, float], str], ...] = ()
    """Every camera's (id, final position, target) in that run, this one's included."""
    case_id: int | None = None
    created: float | None = None
    coverage: float | None = None
    """The run's coverage of all targets (share of area), recorded by the launcher after the run."""
    messages: int | None = None
    """The run's negotiation messages (liveness traffic aside)."""
    recalled: float | None = None
    """When a run last recalled this case (Unix seconds)."""
    saved: int | None = None
    """Negotiation messages that run needed fewer than this case's own run."""

    def prior_solution(self) -> dict:
        """The thesis's prior-solution features: per centroid its position, the angle at the origin between
        camera and centroid, and the camera-centroid distance."""
        camera = np.asarray(self.position)
        rows = {}
        for name, centroid in zip(self.signature.names, self.signature.centroids):
            cosine = camera @ centroid / max(np.linalg.norm(camera) * np.linalg.norm(centroid), 1e-12)
            rows[name] = {"centroid": centroid.tolist(), "angle_deg": float(np.degrees(np.arccos(np.clip(cosine, -1, 1)))),
                          "distance": float(np.linalg.norm(camera - centroid))}
        return rows


_COLUMNS = "signature, position, target, utility, arrangement, case_id, created, coverage, messages, recalled, saved"


class CaseBase:
    """An agent's case base, opened for writing (``writable``) or, for listing it, read-only: a read never
    changes the file, an unusable one is an :class:`InputError`; only a writer moves it aside."""

    def __init__(self, path: str | Path, writable: bool = True):
        self.path = Path(path)
        self._db = self._open_for_writing() if writable else self._open_read_only()

    def _open_for_writing(self) -> sqlite3.Connection:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            return self._checked(sqlite3.connect(self.path))
        except OSError as error:
            raise InputError(self.path.parent, "--casebase", f"cannot create the folder: {error.strerror}") from None
        except sqlite3.OperationalError as problem:  # locked, busy, unwritable: the file may be fine
            raise InputError(self.path, "--casebase", f"cannot open for writing: {problem}") from None
        except (sqlite3.DatabaseError, ValueError) as problem:
            return self._move_aside(problem)

    def _move_aside(self, problem: Exception) -> sqlite3.Connection:
        """An unusable file is kept under another name, and this agent starts with an empty case base."""
        aside = self.path.with_name(f"{self.path.name}.unusable-{int(time.time())}")
        try:
            self.path.replace(aside)
            db = self._checked(sqlite3.connect(self.path))
        except (OSError, sqlite3.DatabaseError) as error:
            raise InputError(self.path, "--casebase", f"{problem}, and cannot be moved aside: {error}") from None
        log.warning("case base %s: %s; moved to %s, starting empty", self.path, problem, aside.name)
        return db

    def _open_read_only(self) -> sqlite3.Connection:
        """The file as it is (``mode=ro``); one of an older schema is upgraded in a copy in memory."""
        try:
            original = sqlite3.connect(f"{self.path.resolve().as_uri()}?mode=ro", uri=True)
            db = original
            try:
                if _schema_version(original) < SCHEMA_VERSION:
                    db = sqlite3.connect(":memory:")
                    original.backup(db)
            finally:
                if db is not original:
                    original.close()
            return self._checked(db, create=False)
        except (sqlite3.DatabaseError, ValueError) as problem:
            raise InputError(self.path, "(case base)", f"not a readable Vantage case base: {problem}") from None

    def _checked(self, db: sqlite3.Connection, create: bool = True) -> sqlite3.Connection:
        """``db`` as a case base of this schema: created if empty (``create``), upgraded if older; closed
        and raised (sqlite3.DatabaseError, ValueError) if it is none."""
        try:
            tables = {row[0] for row in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
            if not tables and create:
                db.executescript(
                    "CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);"
                    "CREATE TABLE cases (case_id INTEGER PRIMARY KEY, signature TEXT NOT NULL, position TEXT NOT NULL,"
                    " target TEXT NOT NULL, utility REAL NOT NULL, solution TEXT NOT NULL, created REAL NOT NULL,"
                    " arrangement TEXT NOT NULL DEFAULT '[]', coverage REAL, messages INTEGER, recalled REAL,"
                    " saved INTEGER);")
                db.executemany("INSERT INTO meta VALUES (?, ?)", [("kind", KIND), ("schema_version", str(SCHEMA_VERSION))])
                db.commit()
                return db
            meta = dict(db.execute("SELECT key, value FROM meta")) if "meta" in tables else {}
            if meta.get("kind") != KIND or "cases" not in tables:
                raise ValueError("not a Vantage case base")
            version = _schema_version(db)
            if version > SCHEMA_VERSION:
                raise ValueError(f"schema version {version} is newer than {SCHEMA_VERSION}")
            if version < SCHEMA_VERSION:
                while str(version) in UPGRADES:
                    db.executescript(UPGRADES[str(version)])
                    version += 1
                db.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(version),))
                db.commit()
            list(db.execute(f"SELECT {_COLUMNS} FROM cases LIMIT 1"))
            return db
        except BaseException:
            db.close()
            raise

    def add(self, case: Case) -> int:
        """Store ``case``; its case_id."""
        cursor = self._db.execute(
            "INSERT INTO cases (signature, position, target, utility, solution, created, arrangement)"
            " VALUES (?, ?, ?, ?, ?, ?, ?)",
            (json.dumps(case.signature.to_json()), json.dumps(list(case.position)), case.target,
             case.utility, json.dumps(case.prior_solution()), time.time(),
             json.dumps([[name, list(position), target] for name, position, target in case.arrangement])))
        self._db.commit()
        return int(cursor.lastrowid)

    def record_run(self, case_id: int, coverage: float, messages: int) -> None:
        """The coverage and negotiation messages of the run that stored ``case_id``."""
        self._db.execute("UPDATE cases SET coverage = ?, messages = ? WHERE case_id = ?", (coverage, messages, case_id))
        self._db.commit()

    def record_recall(self, case_id: int, messages: int) -> None:
        """A run recalled ``case_id`` and negotiated with ``messages`` messages: what it saved."""
        self._db.execute("UPDATE cases SET recalled = ?, saved = messages - ? WHERE case_id = ?",
                         (time.time(), messages, case_id))
        self._db.commit()

    def cases(self) -> list[Case]:
        cases = []
        for row in self._db.execute(f"SELECT {_COLUMNS} FROM cases ORDER BY case_id"):
            signature, position, target, utility, arrangement, case_id, created, coverage, messages, recalled, saved = row
            try:
                members = tuple((str(name), tuple(map(float, where)), str(aim)) for name, where, aim in json.loads(arrangement))
                cases.append(Case(Signature.from_json(json.loads(signature)), tuple(json.loads(position)), target, utility,
                                  members, case_id, created, coverage, messages, recalled, saved))
            except (ValueError, KeyError, TypeError):
                log.warning("case base %s: skipping an unreadable case", self.path)
        return cases

    def close(self) -> None:
        self._db.close()


def _schema_version(db: sqlite3.Connection) -> int:
    """The file's schema version (0 where it says none; raises sqlite3.DatabaseError for no meta table)."""
    try:
        row = db.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
    except sqlite3.OperationalError:
        return 0  # no meta table: _checked says what is wrong
    try:
        return int(row[0]) if row else 0
    except ValueError:
        raise ValueError(f"schema version {row[0]!r} is not a number") from None


def record_run(folder: str | Path, finals: dict[str, dict | None], coverage: float, messages: int) -> None:
    """After a run, in each agent's case base (``folder/<id>.sqlite``): the case it stored gets the run's
    coverage and negotiation messages, the case it started from what the run saved. A case base that
    cannot be written is a warning: the run's result stands."""
    for agent_id, final in sorted(finals.items()):
        cases = (final or {}).get("cases") or {}
        path = Path(folder) / f"{agent_id}.sqlite"
        if not path.is_file() or all(cases.get(kind) is None for kind in ("stored", "recalled")):
            continue
        try:
            base = CaseBase(path)
            try:
                if cases.get("stored") is not None:
                    base.record_run(int(cases["stored"]), coverage, messages)
                if cases.get("recalled") is not None:
                    base.record_recall(int(cases["recalled"]), messages)
            finally:
                base.close()
        except (sqlite3.Error, OSError, ValueError, TypeError, InputError) as problem:
            log.warning("case base %s: not updated: %s", path, problem)
