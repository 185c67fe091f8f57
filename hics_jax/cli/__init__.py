"""The ``hics`` command line. Each sub-command is a thin module over the Python API."""

from ._app import main

__all__ = ["main"]
