"""Tests of motor-sim: physics core and the firmware over a real pty and TCP."""
