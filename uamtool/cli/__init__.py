"""The ``uamtool`` command line: parses, calls a driver, prints, sets the exit code."""

from uamtool.cli.app import app, main

__all__ = ["app", "main"]
