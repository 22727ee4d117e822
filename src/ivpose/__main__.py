"""``python -m ivpose``: the command line."""

from ivpose.cli import app

app()
