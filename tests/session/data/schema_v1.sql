-- session.sqlite as blurmeter wrote it before schema 2 (estimators in sessions); the
-- migration test builds an old database from this, so it must never change.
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
