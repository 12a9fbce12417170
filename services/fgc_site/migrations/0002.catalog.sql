-- fgc site schema 2: the catalog across rigs (captures, images, confirmed objects), projected from the
-- events in the same transaction that ships them, and filled from the events already held.
-- depends: 0001.events

CREATE TABLE captures (
    rig               text NOT NULL,
    capture_id        text NOT NULL,
    trigger_event_id  text NOT NULL,
    time              timestamptz NOT NULL,
    unix_ms           bigint,
    yaw_deg           double precision,
    pitch_deg         double precision,
    grid_index        integer,
    labels            jsonb,
    PRIMARY KEY (rig, capture_id)
);

-- keys: <rig>/<label>/<stem>.jxl, .thumb.jpg, .json (fgc_common.site_registry.OBJECT_KEY)
CREATE TABLE images (
    rig              text NOT NULL,
    stored_event_id  text NOT NULL,
    capture_id       text NOT NULL,
    label            text NOT NULL,
    unix_ms          bigint NOT NULL,
    bytes            bigint NOT NULL,
    sha256           text,
    width            integer,
    height           integer,
    yaw_deg          double precision,
    pitch_deg        double precision,
    key_jxl          text NOT NULL,
    key_thumb        text,
    key_sidecar      text NOT NULL,
    time             timestamptz NOT NULL,
    PRIMARY KEY (rig, stored_event_id)
);
CREATE INDEX images_rig_label_time ON images (rig, label, unix_ms);
CREATE INDEX images_capture ON images (rig, capture_id);

CREATE TABLE objects (
    rig                text NOT NULL,
    key                text NOT NULL,
    stored_event_id    text NOT NULL,
    part               text NOT NULL,
    bytes              bigint NOT NULL,
    sha256             text NOT NULL,
    uploaded_event_id  text NOT NULL,
    time               timestamptz NOT NULL,
    PRIMARY KEY (rig, key)
);
CREATE INDEX objects_image ON objects (rig, stored_event_id);

ALTER TABLE captures ENABLE ROW LEVEL SECURITY;
ALTER TABLE images ENABLE ROW LEVEL SECURITY;
ALTER TABLE objects ENABLE ROW LEVEL SECURITY;
CREATE POLICY rig_inserts_own ON captures FOR INSERT TO fgc_rig WITH CHECK (rig = (SELECT fgc_current_rig()));
CREATE POLICY rig_inserts_own ON images FOR INSERT TO fgc_rig WITH CHECK (rig = (SELECT fgc_current_rig()));
CREATE POLICY rig_inserts_own ON objects FOR INSERT TO fgc_rig WITH CHECK (rig = (SELECT fgc_current_rig()));
CREATE POLICY reader_reads ON captures FOR SELECT TO fgc_reader USING (true);
CREATE POLICY reader_reads ON images FOR SELECT TO fgc_reader USING (true);
CREATE POLICY reader_reads ON objects FOR SELECT TO fgc_reader USING (true);
GRANT INSERT ON captures, images, objects TO fgc_rig;
GRANT SELECT ON captures, images, objects TO fgc_reader;

-- the catalog rows of the events in `src` (a table with the events columns): used for each shipped
-- batch (the session's fgc_staging) and once here for the events already held
CREATE FUNCTION fgc_project_catalog(src text) RETURNS void
LANGUAGE plpgsql AS $$
BEGIN
    EXECUTE format($q$
        INSERT INTO captures (rig, capture_id, trigger_event_id, time, unix_ms, yaw_deg, pitch_deg, grid_index, labels)
        SELECT rig, data->>'capture_id', event_id, time, (data->>'unix_ms')::bigint, (data->>'yaw_deg')::float8,
               (data->>'pitch_deg')::float8, (data->>'grid_index')::integer, data->'labels'
        FROM %s WHERE type = 'fgc.camera.trigger.v1'
        ON CONFLICT DO NOTHING $q$, src);
    EXECUTE format($q$
        INSERT INTO images (rig, stored_event_id, capture_id, label, unix_ms, bytes, sha256, width, height, yaw_deg,
                            pitch_deg, key_jxl, key_thumb, key_sidecar, time)
        SELECT rig, event_id, data->>'capture_id', data->>'label', (data->>'unix_ms')::bigint,
               (data->>'bytes')::bigint, data->>'sha256', (data->>'width')::integer, (data->>'height')::integer,
               (data->>'yaw_deg')::float8, (data->>'pitch_deg')::float8,
               rig || '/' || (data->>'label') || '/' || stem || '.jxl',
               CASE WHEN coalesce(data->>'thumbnail_path', '') <> '' THEN rig || '/' || (data->>'label') || '/' || stem || '.thumb.jpg' END,
               rig || '/' || (data->>'label') || '/' || stem || '.json',
               time
        FROM (SELECT *, regexp_replace(regexp_replace(replace(data->>'path', '\', '/'), '^.*/', ''), '\.jxl$', '') AS stem
              FROM %s WHERE type = 'fgc.image.stored.v1') AS stored
        ON CONFLICT DO NOTHING $q$, src);
    EXECUTE format($q$
        INSERT INTO objects (rig, key, stored_event_id, part, bytes, sha256, uploaded_event_id, time)
        SELECT rig, data->>'key', data->>'stored_event_id', data->>'part', (data->>'bytes')::bigint,
               data->>'sha256', event_id, time
        FROM %s WHERE type = 'fgc.uplink.uploaded.v1'
        ON CONFLICT DO NOTHING $q$, src);
END $$;

SELECT fgc_project_catalog('events');

CREATE OR REPLACE FUNCTION fgc_ingest_staging(lane_name text, batch_last_pos bigint) RETURNS bigint
LANGUAGE plpgsql AS $$
DECLARE
    inserted bigint;
BEGIN
    INSERT INTO events (rig, event_id, type, source, sequence, time, store_pos, data)
        SELECT rig, event_id, type, source, sequence, time, store_pos, data FROM pg_temp.fgc_staging
        ON CONFLICT DO NOTHING;
    GET DIAGNOSTICS inserted = ROW_COUNT;
    PERFORM fgc_project_catalog('pg_temp.fgc_staging');
    INSERT INTO uplink_progress AS p (rig, lane, last_pos, events)
        VALUES (fgc_current_rig(), lane_name, batch_last_pos, inserted)
        ON CONFLICT (rig, lane) DO UPDATE
        SET last_pos = greatest(p.last_pos, excluded.last_pos), events = p.events + excluded.events, updated_at = now();
    RETURN inserted;
END $$;
