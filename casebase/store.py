"""One SQLite case base per agent (``<dir>/<agent id>.sqlite``), with a schema version.

A file that is corrupt, not a Vantage case base, or of a newer schema is moved aside with a warning,
and the agent starts with an empty case base: never a crash, never a silently wrong match.
"""
from __future__ import annotations

import json
import sqlite3
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scene.signature import Signature

SCHEMA_VERSION = 2
"""1: one camera's solution; 2: also the whole final arrangement (files of 1 are upgraded in place)."""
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


class CaseBase:
    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._db = self._open()
        except (sqlite3.DatabaseError, ValueError) as problem:
            aside = self.path.with_name(f"{self.path.name}.unusable-{int(time.time())}")
            self.path.replace(aside)
            print(f"warning: case base {self.path}: {problem}; moved to {aside.name}, starting empty",
                  file=sys.stderr, flush=True)
            self._db = self._open()

    def _open(self) -> sqlite3.Connection:
        db = sqlite3.connect(self.path)
        try:
            tables = {row[0] for row in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
            if not tables:
                db.executescript(
                    "CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);"
                    "CREATE TABLE cases (case_id INTEGER PRIMARY KEY, signature TEXT NOT NULL, position TEXT NOT NULL,"
                    " target TEXT NOT NULL, utility REAL NOT NULL, solution TEXT NOT NULL, created REAL NOT NULL,"
                    " arrangement TEXT NOT NULL DEFAULT '[]');")
                db.executemany("INSERT INTO meta VALUES (?, ?)", [("kind", KIND), ("schema_version", str(SCHEMA_VERSION))])
                db.commit()
                return db
            meta = dict(db.execute("SELECT key, value FROM meta")) if "meta" in tables else {}
            if meta.get("kind") != KIND or "cases" not in tables:
                raise ValueError("not a Vantage case base")
            if int(meta.get("schema_version", "0")) > SCHEMA_VERSION:
                raise ValueError(f"schema version {meta['schema_version']} is newer than {SCHEMA_VERSION}")
            if meta.get("schema_version") == "1":
                db.execute("ALTER TABLE cases ADD COLUMN arrangement TEXT NOT NULL DEFAULT '[]'")
                db.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(SCHEMA_VERSION),))
                db.commit()
            list(db.execute("SELECT signature, position, target, utility, arrangement FROM cases LIMIT 1"))
            return db
        except BaseException:
            db.close()
            raise

    def add(self, case: Case) -> None:
        self._db.execute("INSERT INTO cases (signature, position, target, utility, solution, created, arrangement)"
                         " VALUES (?, ?, ?, ?, ?, ?, ?)",
                         (json.dumps(case.signature.to_json()), json.dumps(list(case.position)), case.target,
                          case.utility, json.dumps(case.prior_solution()), time.time(),
                          json.dumps([[name, list(position), target] for name, position, target in case.arrangement])))
        self._db.commit()

    def cases(self) -> list[Case]:
        cases = []
        for signature, position, target, utility, arrangement in self._db.execute(
                "SELECT signature, position, target, utility, arrangement FROM cases ORDER BY case_id"):
            try:
                members = tuple((str(name), tuple(map(float, where)), str(aim)) for name, where, aim in json.loads(arrangement))
                cases.append(Case(Signature.from_json(json.loads(signature)), tuple(json.loads(position)), target, utility,
                                  members))
            except (ValueError, KeyError, TypeError):
                print(f"warning: case base {self.path}: skipping an unreadable case", file=sys.stderr, flush=True)
        return cases

    def close(self) -> None:
        self._db.close()
