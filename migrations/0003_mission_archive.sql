-- A finished mission an operator archived (ms since the epoch; NULL: not):
-- kept with everything it recorded, left out of the default list.
ALTER TABLE missions ADD COLUMN archived_ms INTEGER;
