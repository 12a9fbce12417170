"""motor-sim: a two-axis motor firmware emulator speaking the fgc firmware protocol over a pty and TCP."""
