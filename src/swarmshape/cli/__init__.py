"""TODO"""
from swarmshape.cli.main import main

__all__ = ["main"]
