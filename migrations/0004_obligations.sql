-- What the ground station owes a boat (I5): its own geofence put back
-- after a mission set ours (kind 'fence', payload the OwnFence as JSON).
-- Written before our fence is sent, open until met or waived by an
-- operator, tried again whenever the boat is heard, across restarts. A
-- mission whose run owes one cannot be deleted.
CREATE TABLE obligations (
    id          INTEGER PRIMARY KEY AUTOINCREMENT,
    sysid       INTEGER NOT NULL,
    kind        TEXT    NOT NULL,
    payload     TEXT    NOT NULL,
    mission_id  INTEGER,
    run_id      INTEGER,
    created_ms  INTEGER NOT NULL,
    tries       INTEGER NOT NULL DEFAULT 0,
    last_try_ms INTEGER,
    last_error  TEXT,
    met_ms      INTEGER,
    waived_ms   INTEGER,
    waived_by   TEXT
);
CREATE INDEX obligations_open ON obligations(sysid) WHERE met_ms IS NULL AND waived_ms IS NULL;
