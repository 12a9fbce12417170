"""fgc_common: what every Python service of fgc needs — envelope, schemas, bus client, config, logging."""

__version__ = "0.1.0"
