"""The command line: one module per command group, each only parsing arguments and calling the library.

``run`` (simulate), ``check`` (safety report), ``view`` / ``animate`` / ``formations``, ``sweep`` /
``sweep-report``, ``serve`` / ``plan-transition``, ``export`` / ``import-skybrush``.
"""

from swarmshape.cli.main import main

__all__ = ["main"]
