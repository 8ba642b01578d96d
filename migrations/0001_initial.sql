-- Times are milliseconds since the Unix epoch (UTC). JSON columns hold documents whose shape
-- the Rust types own (gains, limits, metrics); everything a query filters on is a column.

CREATE TABLE users (
    id            INTEGER PRIMARY KEY,
    username      TEXT NOT NULL UNIQUE COLLATE NOCASE,
    display_name  TEXT NOT NULL,
    role          TEXT NOT NULL CHECK (role IN ('admin', 'therapist', 'reviewer')),
    password_hash TEXT NOT NULL,
    disabled      INTEGER NOT NULL DEFAULT 0,
    created_at    INTEGER NOT NULL
);

-- Browser log-ins (cookie) and personal API tokens (Bearer). Only SHA-256 hashes of the
-- secrets are stored, so a copy of the database logs nobody in.
CREATE TABLE auth_sessions (
    token_hash BLOB PRIMARY KEY,
    user_id    INTEGER NOT NULL REFERENCES users(id) ON DELETE CASCADE,
    created_at INTEGER NOT NULL,
    expires_at INTEGER NOT NULL
);

CREATE TABLE api_tokens (
    id           INTEGER PRIMARY KEY,
    user_id      INTEGER NOT NULL REFERENCES users(id) ON DELETE CASCADE,
    name         TEXT NOT NULL,
    token_hash   BLOB NOT NULL UNIQUE,
    created_at   INTEGER NOT NULL,
    last_used_at INTEGER,
    revoked      INTEGER NOT NULL DEFAULT 0
);

CREATE TABLE patients (
    id              INTEGER PRIMARY KEY,
    identifier      TEXT NOT NULL UNIQUE,
    name            TEXT NOT NULL,
    birth_year      INTEGER,
    body_mass_kg    REAL,
    height_m        REAL,
    thigh_m         REAL,
    shank_m         REAL,
    foot_m          REAL,
    diagnosis_notes TEXT NOT NULL DEFAULT '',
    -- Per-joint ranges and force limits the safety supervisor narrows its limits to.
    limits          TEXT NOT NULL,
    created_at      INTEGER NOT NULL,
    updated_at      INTEGER NOT NULL
);

CREATE TABLE device_profiles (
    id          INTEGER PRIMARY KEY,
    name        TEXT NOT NULL UNIQUE,
    device      TEXT NOT NULL CHECK (device IN ('limb3', 'bws')),
    -- The device::profile::DeviceProfile document: simulated or a serial port.
    connection  TEXT NOT NULL,
    zero_offsets TEXT NOT NULL,
    -- Device-level gains: the joint hold/jog PD, the BWS law's Table 2 gains.
    gains       TEXT NOT NULL,
    created_at  INTEGER NOT NULL,
    updated_at  INTEGER NOT NULL
);

CREATE TABLE programmes (
    id          INTEGER PRIMARY KEY,
    patient_id  INTEGER REFERENCES patients(id) ON DELETE CASCADE,
    name        TEXT NOT NULL,
    device      TEXT NOT NULL CHECK (device IN ('limb3', 'bws')),
    -- Joints, controller and gains, repetitions, speed; or BWS support and pattern.
    settings    TEXT NOT NULL,
    created_at  INTEGER NOT NULL,
    updated_at  INTEGER NOT NULL
);
CREATE INDEX programmes_patient ON programmes(patient_id);

CREATE TABLE trajectories (
    id           INTEGER PRIMARY KEY,
    patient_id   INTEGER NOT NULL REFERENCES patients(id) ON DELETE CASCADE,
    programme_id INTEGER REFERENCES programmes(id) ON DELETE SET NULL,
    name         TEXT NOT NULL,
    -- The session whose Training produced it, if any.
    source_session_id INTEGER,
    time_s       TEXT NOT NULL,
    angles_rad   TEXT NOT NULL,
    created_at   INTEGER NOT NULL
);
CREATE INDEX trajectories_patient ON trajectories(patient_id);

-- The first unloaded Run of a trajectory: the reference interaction and joint torques PFFC
-- tracks on later runs.
CREATE TABLE reference_torques (
    trajectory_id  INTEGER PRIMARY KEY REFERENCES trajectories(id) ON DELETE CASCADE,
    session_id     INTEGER,
    time_s         TEXT NOT NULL,
    tau_r_nm       TEXT NOT NULL,
    tau_joint_nm   TEXT NOT NULL,
    created_at     INTEGER NOT NULL
);

CREATE TABLE sessions (
    id             INTEGER PRIMARY KEY,
    user_id        INTEGER NOT NULL REFERENCES users(id),
    patient_id     INTEGER REFERENCES patients(id) ON DELETE SET NULL,
    programme_id   INTEGER REFERENCES programmes(id) ON DELETE SET NULL,
    trajectory_id  INTEGER REFERENCES trajectories(id) ON DELETE SET NULL,
    device         TEXT NOT NULL,
    mode           TEXT NOT NULL CHECK (mode IN ('training', 'run', 'bws')),
    settings       TEXT NOT NULL,
    started_at     INTEGER NOT NULL,
    ended_at       INTEGER,
    -- NULL while recording.
    outcome        TEXT CHECK (outcome IN ('completed', 'stopped', 'protective_stop', 'interrupted')),
    stop_cause     TEXT,
    first_tick     INTEGER,
    tick_hz        REAL NOT NULL,
    sample_count   INTEGER NOT NULL DEFAULT 0,
    dropped_samples INTEGER NOT NULL DEFAULT 0,
    -- The channel names, in the order of the chunks' channel numbers.
    channels       TEXT NOT NULL,
    metrics        TEXT,
    notes          TEXT NOT NULL DEFAULT ''
);
CREATE INDEX sessions_patient ON sessions(patient_id, started_at);
CREATE INDEX sessions_open ON sessions(outcome) WHERE outcome IS NULL;

-- Samples: one row per channel per run of consecutive ticks (up to a second), the values
-- as little-endian f32. A 10-minute session is 600 rows per channel; a plot reads only the
-- channels it shows. A rowid table (not WITHOUT ROWID): its 4 kB blobs would overflow the
-- index b-tree's pages.
CREATE TABLE sample_chunks (
    session_id INTEGER NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
    channel    INTEGER NOT NULL,
    start_tick INTEGER NOT NULL,
    len        INTEGER NOT NULL,
    data       BLOB NOT NULL,
    UNIQUE (session_id, channel, start_tick)
);

-- Append-only: the triggers refuse edits and deletions.
CREATE TABLE audit_log (
    id          INTEGER PRIMARY KEY,
    at          INTEGER NOT NULL,
    user_id     INTEGER,
    username    TEXT,
    action      TEXT NOT NULL,
    target_kind TEXT,
    target_id   INTEGER,
    patient_id  INTEGER,
    detail      TEXT NOT NULL DEFAULT ''
);
CREATE INDEX audit_at ON audit_log(at);
CREATE TRIGGER audit_log_no_update BEFORE UPDATE ON audit_log
BEGIN SELECT RAISE(ABORT, 'the audit log is append-only'); END;
CREATE TRIGGER audit_log_no_delete BEFORE DELETE ON audit_log
BEGIN SELECT RAISE(ABORT, 'the audit log is append-only'); END;
