"""encoder-worker: turns spooled camera frames into rotated JPEG XL files and announces each one."""
