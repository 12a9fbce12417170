"""scheduler: the capture state machine (move -> settle -> trigger), scan grid and operator overrides."""
