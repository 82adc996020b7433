-- usv-gcs mission store.
-- Times are milliseconds since the Unix epoch; mission_time is the
-- mission's own clock in seconds (simulated time when sped up).

CREATE TABLE missions (
    id          INTEGER PRIMARY KEY AUTOINCREMENT,
    name        TEXT    NOT NULL,
    spec        TEXT    NOT NULL,          -- MissionSpec as JSON
    state       TEXT    NOT NULL,          -- draft | running | paused | interrupted | completed | aborted | failed
    error       TEXT,
    created_ms  INTEGER NOT NULL,
    updated_ms  INTEGER NOT NULL
);

CREATE TABLE runs (
    id          INTEGER PRIMARY KEY AUTOINCREMENT,
    mission_id  INTEGER NOT NULL REFERENCES missions(id) ON DELETE CASCADE,
    started_ms  INTEGER NOT NULL,
    ended_ms    INTEGER,
    state       TEXT    NOT NULL,
    vessels     TEXT    NOT NULL,          -- JSON list of system ids, slot order
    report      TEXT                       -- JSON, when ended
);
CREATE INDEX runs_mission ON runs(mission_id);

CREATE TABLE vessels (
    sysid        INTEGER PRIMARY KEY,
    vehicle_type INTEGER NOT NULL,
    autopilot    INTEGER NOT NULL,
    address      TEXT    NOT NULL,
    first_seen_ms INTEGER NOT NULL,
    last_seen_ms  INTEGER NOT NULL
);

CREATE TABLE snapshots (
    id           INTEGER PRIMARY KEY AUTOINCREMENT,
    run_id       INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
    created_ms   INTEGER NOT NULL,
    mission_time REAL    NOT NULL,
    covered      INTEGER NOT NULL,
    active       INTEGER NOT NULL,
    maps         BLOB    NOT NULL,         -- deflate-compressed bitsets: union, per-vessel maps, swept maps, cover times
    state        TEXT    NOT NULL          -- JSON: metrics so far
);
CREATE INDEX snapshots_run ON snapshots(run_id, mission_time);

CREATE TABLE track_points (
    run_id       INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
    sysid        INTEGER NOT NULL,
    mission_time REAL    NOT NULL,
    time_ms      INTEGER NOT NULL,
    lat          REAL    NOT NULL,
    lon          REAL    NOT NULL,
    heading_deg  REAL,
    speed_mps    REAL
);
CREATE INDEX track_points_run ON track_points(run_id, sysid, mission_time);

CREATE TABLE events (
    id           INTEGER PRIMARY KEY AUTOINCREMENT,
    time_ms      INTEGER NOT NULL,
    mission_id   INTEGER REFERENCES missions(id) ON DELETE CASCADE,
    run_id       INTEGER,
    mission_time REAL,
    sysid        INTEGER,
    kind         TEXT    NOT NULL,
    detail       TEXT    NOT NULL          -- JSON
);
CREATE INDEX events_mission ON events(mission_id, id);
