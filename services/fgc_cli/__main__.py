"""python -m fgc_cli == fgc."""

from .main import app

app()
