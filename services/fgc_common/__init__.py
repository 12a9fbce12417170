"""fgc_common: the runtime every Python service of fgc imports — registry, envelope, schemas, bus, config, logs.

The bottom layer: it imports nothing of ours (the tooling is fgc_contracts, the test double fgc_testing;
docs/contributing.md, "Where code lives").
"""

__version__ = "0.1.0"
