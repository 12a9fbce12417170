"""The uplink: ships the rig's event store and images to the site, exactly once, through hours offline."""
