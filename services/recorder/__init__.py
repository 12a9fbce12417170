"""recorder: the append-only event store of fgc — every event once, queryable, replayable, exportable."""
