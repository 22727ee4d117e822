"""``python -m ivpose``: the command line."""

from ivpose.cli import app

if __name__ == "__main__":
    app()
