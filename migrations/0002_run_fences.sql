-- The boats' own geofences, read before a run set ours and put back when it
-- ends: JSON list of {sysid, own: {items, enabled, circle_m}}.
ALTER TABLE runs ADD COLUMN fences TEXT;
