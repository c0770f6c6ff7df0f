"""The ``ladips`` command line (``ladips run``, ``ladips plot``, ``ladips reproduce``)."""

from .main import build_parser, main

__all__ = ["build_parser", "main"]
