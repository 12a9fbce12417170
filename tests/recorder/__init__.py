"""Tests of the recorder: pure cores, the service against a real broker, replay, export, CLI."""
