-- fgc site schema 3: what the site dashboard asks of every rig at once — its captures of the last hour and
-- its newest image — answered from an index per rig and time rather than a scan of the catalog.
-- depends: 0002.catalog

CREATE INDEX captures_rig_time ON captures (rig, time);
CREATE INDEX images_rig_ms ON images (rig, unix_ms);
