"""motor-gateway: the serial link to the motor firmware, calibrated onto the fgc bus."""
