"""Tests of motor-gateway: protocol, geometry, core, and the service against a real broker and motor-sim."""
