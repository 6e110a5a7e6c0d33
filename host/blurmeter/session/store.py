"""The session folder on disk: ``session.sqlite`` (WAL) and the images in the paper's layout.

Crash safety rests on one order of operations per capture:

1. the image bytes go to a temporary file next to their final name, are fsynced, renamed into
   place and the folder is fsynced (:func:`write_durably`);
2. then one SQLite transaction inserts the capture row (``synchronous=FULL`` in WAL mode: a
   committed transaction survives a power cut);
3. then ``images/manifest.csv`` is rewritten from the database (temp file + rename).

A kill between 1 and 2 leaves an image without a row; :meth:`SessionStore.reconcile` (run on
resume) moves such files to ``orphans/`` so the capture is taken again under the same number.
Nothing is ever half-written under its final name, and no capture can be in the database twice
(``UNIQUE(level_index, n)``).
"""

from __future__ import annotations

import csv
import errno
import hashlib
import io
import json
import os
import sqlite3
from datetime import datetime, timezone
from pathlib import Path

from ._json import to_json_text

__all__ = ["SessionStore", "StoreError", "write_durably", "DB_NAME", "PLAN_NAME", "MANIFEST_COLUMNS",
           "utc_now", "column", "SCHEMA_VERSION", "ADDED_CAPTURE_COLUMNS", "ADDED_LEVEL_COLUMNS"]

DB_NAME = "session.sqlite"
PLAN_NAME = "plan.toml"
SCHEMA_VERSION = 3
#: ``reference_velocity`` (appended in schema 3) is the capture's reference speed: what
#: ``blurmeter batch`` of the images folder fits on (docs/reference.md).
MANIFEST_COLUMNS = ("path", "velocity", "measured_velocity", "set_velocity", "delay_ms", "seq",
                    "capture_id", "reference_velocity")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS session (
    id INTEGER PRIMARY KEY CHECK (id = 1),
    schema_version INTEGER NOT NULL,
    name TEXT NOT NULL,
    created_utc TEXT NOT NULL,
    state TEXT NOT NULL,              -- running | finished | failed (interrupted is derived)
    reason TEXT NOT NULL DEFAULT '',
    rig_url TEXT NOT NULL DEFAULT '',
    camera_spec TEXT NOT NULL DEFAULT '',
    camera_json TEXT NOT NULL DEFAULT '{}',
    banner TEXT NOT NULL DEFAULT '',
    blurmeter_version TEXT NOT NULL DEFAULT '',
    finished_utc TEXT
);
CREATE TABLE IF NOT EXISTS levels (
    level_index INTEGER PRIMARY KEY,
    velocity REAL NOT NULL,           -- m/s, nominal
    folder TEXT NOT NULL,             -- images/<folder>/
    direction TEXT NOT NULL,
    planned INTEGER NOT NULL,
    status TEXT NOT NULL DEFAULT 'pending',   -- pending | running | done | failed
    reason TEXT NOT NULL DEFAULT '',
    delay_ms REAL,                    -- delay used for the captures (last one set)
    stable_mps REAL                   -- measured speed when the rig reported stable
);
CREATE TABLE IF NOT EXISTS captures (
    id INTEGER PRIMARY KEY,
    level_index INTEGER NOT NULL REFERENCES levels(level_index),
    n INTEGER NOT NULL,               -- 1-based image number within the level
    velocity REAL NOT NULL,           -- m/s, nominal level
    set_mps REAL NOT NULL,            -- target speed reported with the shot
    measured_mps REAL NOT NULL,       -- rig's measured speed at the shot
    slot_mps REAL,                    -- single-slot speed (protocol v2 SHOT field), if sent
    delay_ms REAL NOT NULL,           -- delay setting
    actual_delay_ms REAL,             -- confirmed shutter start - beam edge
    manual INTEGER NOT NULL,
    direction TEXT NOT NULL,
    seq INTEGER NOT NULL,             -- board's shot counter
    t_rig_s REAL,                     -- rig clock at the image
    t_utc TEXT NOT NULL,
    file TEXT NOT NULL,               -- relative to the session folder
    sha256 TEXT NOT NULL,
    maq REAL, maq_std REAL,           -- px
    valid_mape REAL, valid_rope REAL, valid_maq REAL,   -- 0-1
    marker_x REAL, marker_y REAL,     -- px, 1-based (crop convention)
    marker_offset_px REAL,            -- along the motion from the crop centre, + = downstream
    error TEXT NOT NULL DEFAULT '',   -- why the image is not usable for the calibration
    reason TEXT NOT NULL DEFAULT '',  -- pipeline's note when it found no MAQ
    meta_json TEXT NOT NULL DEFAULT '{}',
    UNIQUE (level_index, n)
);
CREATE TABLE IF NOT EXISTS attempts (  -- every shot that did not become a capture
    id INTEGER PRIMARY KEY,
    level_index INTEGER NOT NULL,
    n INTEGER NOT NULL,
    seq INTEGER,
    kind TEXT NOT NULL,               -- no-image | corrupt | no-shot | rig-error | disk
    detail TEXT NOT NULL,
    t_utc TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS delay_trials (  -- every delay the automatic delay tried
    id INTEGER PRIMARY KEY,
    level_index INTEGER NOT NULL,
    delay_ms REAL NOT NULL,
    seq INTEGER,
    measured_mps REAL,
    marker_offset_px REAL,            -- NULL: marker not found in the frame
    outcome TEXT NOT NULL,            -- centred | adjust | search | no-image
    t_utc TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS calibrations (
    id INTEGER PRIMARY KEY,
    created_utc TEXT NOT NULL,
    n_images INTEGER NOT NULL,
    summary_json TEXT NOT NULL,       -- summary.json document of blurmeter batch
    model_json TEXT,                  -- calibration model (restricted fit), NULL if none
    error TEXT NOT NULL DEFAULT ''
);
CREATE TABLE IF NOT EXISTS log (
    id INTEGER PRIMARY KEY,
    t_utc TEXT NOT NULL,
    level TEXT NOT NULL,
    text TEXT NOT NULL
);
"""


#: Columns added to ``captures`` after schema 1, with their SQL types. A new database gets them
#: at creation; an older one in :meth:`SessionStore.migrate` (one transaction). NULL in a
#: migrated row means "not recorded" (e.g. the estimator value of a capture from before).
ADDED_CAPTURE_COLUMNS = (
    ("estimator", "TEXT"),                # registry name of the plan's estimator (schema 2)
    ("value", "REAL"),                    # its reading, in `unit`; NULL when not measurable
    ("unit", "TEXT"),                     # px | score
    ("measurable", "INTEGER"),            # the estimator's own verdict: 1 | 0
    ("estimator_reason", "TEXT"),         # why not measurable ('' when it is)
    ("crop_marker_offset_px", "REAL"),    # results.csv's marker_offset_px: the pipeline's marker
                                          # finder on the crop (px, + = right; NULL: none found)
)

#: Columns added to ``levels`` in schema 3: the speed readings of the level while the board said
#: it was stable (docs/reference.md). NULL: not recorded (a level run before schema 3).
ADDED_LEVEL_COLUMNS = (
    ("stable_readings_json", "TEXT"),     # [[t_rig_s, measured m/s], ...] while stable
    ("stable_n", "INTEGER"),              # how many readings
    ("stable_mean_mps", "REAL"),          # their mean (m/s)
    ("stable_sd_mps", "REAL"),            # their sample sd (m/s; NULL below 2 readings)
    ("stable_window_s", "REAL"),          # rig time from the first to the last reading (s)
)


class StoreError(Exception):
    """Session storage failed; ``kind`` is ``"disk-full"``, ``"io"`` or ``"format"``."""

    def __init__(self, message: str, kind: str = "io"):
        super().__init__(message)
        self.kind = kind


def column(row, name: str, default=None):
    """``row[name]``, or ``default`` for a column an older (unmigrated, read-only) database lacks."""
    try:
        value = row[name]
    except (IndexError, KeyError):
        return default
    return default if value is None else value


def capture_reference(row) -> tuple[float, str]:
    """A capture's reference speed (m/s) and what it is: the slot speed at the shot (protocol 2's
    ``SHOT`` field), else the board's one-revolution average at the shot (a protocol-1 board)."""
    slot = column(row, "slot_mps")
    if slot is not None:
        return float(slot), "slot"
    return float(row["measured_mps"]), "revolution"


def utc_now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


def _write_all(fd: int, data: bytes) -> None:
    """The write layer (tests inject ENOSPC here)."""
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return  # platforms without directory fds (Windows): the rename is what we can do
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_durably(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that either the whole file or nothing is there after a crash."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name("." + path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    try:
        try:
            _write_all(fd, data)
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        try:
            tmp.unlink()
        except OSError:
            pass
        raise
    _fsync_dir(path.parent)


def _disk_error(exc: BaseException, what: str) -> StoreError:
    full = (isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT)) or (
        isinstance(exc, sqlite3.OperationalError) and "full" in str(exc).lower())
    if full:
        return StoreError(f"disk full while {what}: free some space, then run "
                          f"'blurmeter session resume' on this folder (everything committed is kept)",
                          "disk-full")
    detail = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
    return StoreError(f"storage error while {what}: {detail}", "io")


class SessionStore:
    """One session folder. ``SessionStore(folder)`` opens an existing one read-write."""

    def __init__(self, folder, *, readonly: bool = False):
        self.folder = Path(folder)
        self.db_path = self.folder / DB_NAME
        if not self.db_path.is_file():
            raise StoreError(f"{self.folder} is not a blurmeter session (no {DB_NAME})", "format")
        if readonly:
            uri = f"file:{self.db_path.resolve()}?mode=ro"
            self.conn = sqlite3.connect(uri, uri=True, timeout=10, check_same_thread=False)
        else:
            self.conn = sqlite3.connect(self.db_path, timeout=10, check_same_thread=False)
            self._setup()
        self.conn.row_factory = sqlite3.Row
        #: Notes of a schema migration made on opening (read-write only), for the session log.
        self.migrated: list[str] = [] if readonly else self.migrate()

    def capture_columns(self) -> set[str]:
        return {r[1] for r in self.conn.execute("PRAGMA table_info(captures)")}

    def migrate(self) -> list[str]:
        """Bring an older database to :data:`SCHEMA_VERSION`, all in one transaction.

        A read-only view never migrates: readers take a missing column as NULL
        (:func:`column`). Returns what was done (empty when nothing was needed).
        """
        missing = [(n, t) for n, t in ADDED_CAPTURE_COLUMNS if n not in self.capture_columns()]
        level_cols = {r[1] for r in self.conn.execute("PRAGMA table_info(levels)")}
        missing_levels = [(n, t) for n, t in ADDED_LEVEL_COLUMNS if n not in level_cols]
        version = self.session_row()["schema_version"]
        if not missing and not missing_levels and version >= SCHEMA_VERSION:
            return []
        try:
            # sqlite3 leaves DDL outside its implicit transactions: BEGIN by hand, so a kill or a
            # full disk mid-migration leaves the old schema whole, never half the columns.
            self.conn.execute("BEGIN IMMEDIATE")
            try:
                for name, sql_type in missing:
                    self.conn.execute(f"ALTER TABLE captures ADD COLUMN {name} {sql_type}")
                for name, sql_type in missing_levels:
                    self.conn.execute(f"ALTER TABLE levels ADD COLUMN {name} {sql_type}")
                self.conn.execute("UPDATE session SET schema_version = ? WHERE id = 1", (SCHEMA_VERSION,))
            except BaseException:
                self.conn.execute("ROLLBACK")
                raise
            self.conn.execute("COMMIT")
        except sqlite3.Error as exc:
            raise _disk_error(exc, "migrating session.sqlite to the current schema") from None
        return [f"session.sqlite migrated from schema {version} to {SCHEMA_VERSION} "
                f"(captures gained {', '.join(n for n, _ in missing) or 'no columns'}; levels gained "
                f"{', '.join(n for n, _ in missing_levels) or 'no columns'})"]

    def _setup(self) -> None:
        self.conn.execute("PRAGMA journal_mode=WAL")
        self.conn.execute("PRAGMA synchronous=FULL")
        self.conn.execute("PRAGMA foreign_keys=ON")

    @classmethod
    def create(cls, folder, *, name: str, plan_toml: str, levels, folders, directions, per_level: int,
               rig_url: str = "", camera_spec: str = "", camera_info: dict | None = None,
               banner: str = "") -> "SessionStore":
        from .. import __version__

        folder = Path(folder)
        if folder.exists() and any(folder.iterdir()):
            raise StoreError(f"session folder {folder} exists and is not empty; choose another --out "
                             "or resume it with 'blurmeter session resume'", "format")
        try:
            (folder / "images").mkdir(parents=True, exist_ok=True)
            write_durably(folder / PLAN_NAME, plan_toml.encode("utf-8"))
            conn = sqlite3.connect(folder / DB_NAME)
            conn.execute("PRAGMA journal_mode=WAL")
            conn.execute("PRAGMA synchronous=FULL")
            with conn:
                conn.executescript(_SCHEMA)
                for name, sql_type in ADDED_CAPTURE_COLUMNS:
                    conn.execute(f"ALTER TABLE captures ADD COLUMN {name} {sql_type}")
                for name, sql_type in ADDED_LEVEL_COLUMNS:
                    conn.execute(f"ALTER TABLE levels ADD COLUMN {name} {sql_type}")
            with conn:
                conn.execute("INSERT INTO session (id, schema_version, name, created_utc, state, rig_url, "
                             "camera_spec, camera_json, banner, blurmeter_version) "
                             "VALUES (1, ?, ?, ?, 'running', ?, ?, ?, ?, ?)",
                             (SCHEMA_VERSION, name, utc_now(), rig_url, camera_spec,
                              json.dumps(camera_info or {}), banner, __version__))
                conn.executemany("INSERT INTO levels (level_index, velocity, folder, direction, planned) "
                                 "VALUES (?, ?, ?, ?, ?)",
                                 [(i, float(v), f, d, per_level)
                                  for i, (v, f, d) in enumerate(zip(levels, folders, directions))])
            conn.close()
        except (OSError, sqlite3.Error) as exc:
            raise _disk_error(exc, f"creating the session in {folder}") from None
        return cls(folder)

    # -- reading --------------------------------------------------------------------------
    def session_row(self) -> sqlite3.Row:
        return self.conn.execute("SELECT * FROM session WHERE id = 1").fetchone()

    def levels(self) -> list[sqlite3.Row]:
        return self.conn.execute("SELECT * FROM levels ORDER BY level_index").fetchall()

    def captures(self, level_index: int | None = None) -> list[sqlite3.Row]:
        if level_index is None:
            return self.conn.execute("SELECT * FROM captures ORDER BY level_index, n").fetchall()
        return self.conn.execute("SELECT * FROM captures WHERE level_index = ? ORDER BY n",
                                 (level_index,)).fetchall()

    def set_capture_fields(self, updates: list[tuple[int, dict]]) -> None:
        """Fill columns of committed captures (``[(id, {column: value})]``) in one transaction."""
        allowed = {n for n, _ in ADDED_CAPTURE_COLUMNS}
        try:
            with self.conn:
                for cid, values in updates:
                    assert set(values) <= allowed, values
                    cols = ", ".join(f"{k} = ?" for k in values)
                    self.conn.execute(f"UPDATE captures SET {cols} WHERE id = ?", (*values.values(), cid))
        except sqlite3.Error as exc:
            raise _disk_error(exc, "updating captures") from None

    def captured_count(self, level_index: int) -> int:
        return self.conn.execute("SELECT COUNT(*) FROM captures WHERE level_index = ?",
                                 (level_index,)).fetchone()[0]

    def next_n(self, level_index: int) -> int:
        row = self.conn.execute("SELECT MAX(n) FROM captures WHERE level_index = ?", (level_index,)).fetchone()
        return (row[0] or 0) + 1

    def table(self, name: str) -> list[sqlite3.Row]:
        if name not in ("attempts", "delay_trials", "calibrations", "log"):
            raise ValueError(name)
        return self.conn.execute(f"SELECT * FROM {name} ORDER BY id").fetchall()

    def latest_calibration(self) -> sqlite3.Row | None:
        return self.conn.execute("SELECT * FROM calibrations ORDER BY id DESC LIMIT 1").fetchone()

    def integrity(self) -> str:
        return self.conn.execute("PRAGMA integrity_check").fetchone()[0]

    # -- writing --------------------------------------------------------------------------
    def _tx(self, what: str, sql: str, params=()) -> int:
        try:
            with self.conn:
                cur = self.conn.execute(sql, params)
            return cur.lastrowid
        except sqlite3.Error as exc:
            raise _disk_error(exc, what) from None

    def set_state(self, state: str, reason: str = "") -> None:
        finished = utc_now() if state in ("finished", "failed") else None
        self._tx("recording the session state",
                 "UPDATE session SET state = ?, reason = ?, finished_utc = ? WHERE id = 1",
                 (state, reason, finished))

    def set_connection(self, rig_url: str, camera_spec: str, camera_info: dict, banner: str) -> None:
        self._tx("recording the connection", "UPDATE session SET rig_url = ?, camera_spec = ?, "
                 "camera_json = ?, banner = ? WHERE id = 1",
                 (rig_url, camera_spec, json.dumps(camera_info), banner))

    def set_level(self, level_index: int, **values) -> None:
        allowed = {"status", "reason", "delay_ms", "stable_mps", "direction"} | {
            n for n, _ in ADDED_LEVEL_COLUMNS}
        assert set(values) <= allowed, values
        cols = ", ".join(f"{k} = ?" for k in values)
        self._tx("recording a level", f"UPDATE levels SET {cols} WHERE level_index = ?",
                 (*values.values(), level_index))

    def log(self, level: str, text: str) -> None:
        self._tx("writing the log", "INSERT INTO log (t_utc, level, text) VALUES (?, ?, ?)",
                 (utc_now(), level, text))

    def add_attempt(self, level_index: int, n: int, seq, kind: str, detail: str) -> None:
        self._tx("recording a failed shot", "INSERT INTO attempts (level_index, n, seq, kind, detail, t_utc) "
                 "VALUES (?, ?, ?, ?, ?, ?)", (level_index, n, seq, kind, detail, utc_now()))

    def add_delay_trial(self, level_index: int, delay_ms: float, seq, measured_mps, offset_px, outcome) -> None:
        self._tx("recording a delay trial", "INSERT INTO delay_trials (level_index, delay_ms, seq, measured_mps, "
                 "marker_offset_px, outcome, t_utc) VALUES (?, ?, ?, ?, ?, ?, ?)",
                 (level_index, delay_ms, seq, measured_mps, offset_px, outcome, utc_now()))

    def add_calibration(self, n_images: int, summary: dict, model: dict | None, error: str) -> None:
        self._tx("storing the calibration", "INSERT INTO calibrations (created_utc, n_images, summary_json, "
                 "model_json, error) VALUES (?, ?, ?, ?, ?)",
                 (utc_now(), n_images, to_json_text(summary),
                  to_json_text(model) if model is not None else None, error))

    def image_relpath(self, folder: str, n: int, suffix: str) -> str:
        return f"images/{folder}/{n}{suffix}"

    def commit_capture(self, row: dict, data: bytes) -> int:
        """Write the image durably, then insert its row in one transaction; returns the row id."""
        rel = row["file"]
        path = self.folder / rel
        try:
            write_durably(path, data)
        except OSError as exc:
            raise _disk_error(exc, f"writing {rel}") from None
        row = dict(row, sha256=hashlib.sha256(data).hexdigest(), t_utc=utc_now())
        cols = ", ".join(row)
        marks = ", ".join("?" for _ in row)
        try:
            with self.conn:
                cur = self.conn.execute(f"INSERT INTO captures ({cols}) VALUES ({marks})", tuple(row.values()))
        except sqlite3.Error as exc:
            # The file is in place but not committed: remove it so the folder matches the database.
            try:
                path.unlink()
            except OSError:
                pass
            raise _disk_error(exc, f"committing {rel}") from None
        self.write_manifest()
        return cur.lastrowid

    def write_manifest(self) -> None:
        """``images/manifest.csv`` from the committed captures (derived data: rebuilt at will)."""
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(MANIFEST_COLUMNS)
        for c in self.conn.execute("SELECT c.*, l.folder FROM captures c JOIN levels l USING (level_index) "
                                   "ORDER BY c.level_index, c.n"):
            writer.writerow([c["file"].removeprefix("images/"), c["folder"], f"{c['measured_mps']:.3f}",
                             f"{c['set_mps']:.3f}", f"{c['delay_ms']:.3f}", c["seq"], c["id"],
                             f"{capture_reference(c)[0]:.3f}"])
        try:
            write_durably(self.folder / "images" / "manifest.csv", buf.getvalue().encode("utf-8"))
        except OSError as exc:
            raise _disk_error(exc, "writing images/manifest.csv") from None

    def reconcile(self) -> list[str]:
        """Make the folder match the database after a crash; returns what was done, one line each."""
        notes = []
        known = {c["file"] for c in self.captures()}
        images = self.folder / "images"
        orphans = self.folder / "orphans"
        for path in sorted(images.rglob("*")) if images.is_dir() else []:
            if not path.is_file() or path.name == "manifest.csv":
                continue
            rel = path.relative_to(self.folder).as_posix()
            if path.name.startswith(".") and path.name.endswith(".tmp"):
                path.unlink()
                notes.append(f"removed half-written {rel}")
            elif rel not in known:
                orphans.mkdir(exist_ok=True)
                target = orphans / rel.replace("/", "_")
                os.replace(path, target)
                notes.append(f"moved uncommitted {rel} to orphans/ (it will be captured again)")
        for rel in sorted(known):
            if not (self.folder / rel).is_file():
                notes.append(f"committed image {rel} is missing from the folder")
        self.write_manifest()
        return notes

    def close(self) -> None:
        try:
            self.conn.close()
        except sqlite3.Error:
            pass
