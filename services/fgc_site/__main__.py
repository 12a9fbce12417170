"""`python -m fgc_site ...` (docs/fleet.md)."""

from .main import app

app(prog_name="fgc-site")
