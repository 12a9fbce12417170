"""The site: PostgreSQL, SeaweedFS and a central Mosquitto many rigs ship to, run and provisioned by our own code."""
