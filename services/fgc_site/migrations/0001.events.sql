-- fgc site schema 1: the rigs, every rig's events (partitioned by month), each rig's progress per lane,
-- and row-level security so that a rig's role writes only its own rows. Rows: fgc_common/site_registry.py.

CREATE TABLE rigs (
    rig         text PRIMARY KEY CHECK (rig ~ '^[A-Za-z0-9_-]{1,32}$'),
    role        name NOT NULL UNIQUE,
    created_at  timestamptz NOT NULL DEFAULT now()
);

-- PostgreSQL wants the partition key in every unique constraint of a partitioned table, so the key is
-- (rig, event_id, time): a rig's store holds each id once with one time, so it is unique exactly
-- when (rig, event_id) is (docs/fleet.md, "The schema").
CREATE TABLE events (
    rig          text NOT NULL,
    event_id     text NOT NULL,
    type         text NOT NULL,
    source       text NOT NULL,
    sequence     bigint NOT NULL,
    time         timestamptz NOT NULL,
    store_pos    bigint NOT NULL,
    data         jsonb NOT NULL,
    received_at  timestamptz NOT NULL DEFAULT now(),
    PRIMARY KEY (rig, event_id, time)
) PARTITION BY RANGE (time);
CREATE INDEX events_rig_type_time ON events (rig, type, time);
-- a rig clock years off, or a month nobody made ahead: kept, never refused
CREATE TABLE events_default PARTITION OF events DEFAULT;

CREATE TABLE uplink_progress (
    rig         text NOT NULL,
    lane        text NOT NULL,
    last_pos    bigint NOT NULL,
    events      bigint NOT NULL DEFAULT 0,
    updated_at  timestamptz NOT NULL DEFAULT now(),
    PRIMARY KEY (rig, lane)
);

-- monthly partitions from 2024-01 up to months_ahead past the current month; returns how many it made
CREATE FUNCTION fgc_ensure_partitions(months_ahead integer) RETURNS integer
LANGUAGE plpgsql AS $$
DECLARE
    m date := date '2024-01-01';
    last date := (date_trunc('month', now() AT TIME ZONE 'UTC') + make_interval(months => months_ahead))::date;
    made integer := 0;
    part text;
BEGIN
    WHILE m <= last LOOP
        part := 'events_' || to_char(m, 'YYYY_MM');
        IF to_regclass(part) IS NULL THEN
            EXECUTE format('CREATE TABLE %I PARTITION OF events FOR VALUES FROM (%L) TO (%L)',
                           part, m::text || ' 00:00:00+00', (m + interval '1 month')::date::text || ' 00:00:00+00');
            made := made + 1;
        END IF;
        m := (m + interval '1 month')::date;
    END LOOP;
    RETURN made;
END $$;
SELECT fgc_ensure_partitions(3);

DO $$ BEGIN
    IF NOT EXISTS (SELECT FROM pg_roles WHERE rolname = 'fgc_rig') THEN CREATE ROLE fgc_rig NOLOGIN; END IF;
    IF NOT EXISTS (SELECT FROM pg_roles WHERE rolname = 'fgc_reader') THEN CREATE ROLE fgc_reader NOLOGIN; END IF;
END $$;

-- the rig of the session's login role (SECURITY DEFINER: a rig role cannot read `rigs` itself)
CREATE FUNCTION fgc_current_rig() RETURNS text
LANGUAGE sql STABLE SECURITY DEFINER SET search_path = public AS $$
    SELECT rig FROM rigs WHERE role = session_user
$$;

ALTER TABLE events ENABLE ROW LEVEL SECURITY;
CREATE POLICY rig_inserts_own ON events FOR INSERT TO fgc_rig WITH CHECK (rig = (SELECT fgc_current_rig()));
CREATE POLICY reader_reads ON events FOR SELECT TO fgc_reader USING (true);
ALTER TABLE uplink_progress ENABLE ROW LEVEL SECURITY;
CREATE POLICY rig_own_progress ON uplink_progress FOR ALL TO fgc_rig
    USING (rig = (SELECT fgc_current_rig())) WITH CHECK (rig = (SELECT fgc_current_rig()));
CREATE POLICY reader_reads ON uplink_progress FOR SELECT TO fgc_reader USING (true);

GRANT INSERT ON events TO fgc_rig;
GRANT SELECT, INSERT, UPDATE ON uplink_progress TO fgc_rig;
GRANT SELECT ON rigs, events, uplink_progress TO fgc_reader;

-- one shipping transaction: the session's staged batch (COPY into the temporary fgc_staging) into
-- events, once by key, and the lane's cursor advanced, all as the rig's own role (row-level security
-- applies). Returns how many rows were new.
CREATE FUNCTION fgc_ingest_staging(lane_name text, batch_last_pos bigint) RETURNS bigint
LANGUAGE plpgsql AS $$
DECLARE
    inserted bigint;
BEGIN
    INSERT INTO events (rig, event_id, type, source, sequence, time, store_pos, data)
        SELECT rig, event_id, type, source, sequence, time, store_pos, data FROM pg_temp.fgc_staging
        ON CONFLICT DO NOTHING;
    GET DIAGNOSTICS inserted = ROW_COUNT;
    INSERT INTO uplink_progress AS p (rig, lane, last_pos, events)
        VALUES (fgc_current_rig(), lane_name, batch_last_pos, inserted)
        ON CONFLICT (rig, lane) DO UPDATE
        SET last_pos = greatest(p.last_pos, excluded.last_pos), events = p.events + excluded.events, updated_at = now();
    RETURN inserted;
END $$;
REVOKE EXECUTE ON FUNCTION fgc_ingest_staging(text, bigint) FROM PUBLIC;
GRANT EXECUTE ON FUNCTION fgc_ingest_staging(text, bigint) TO fgc_rig;
