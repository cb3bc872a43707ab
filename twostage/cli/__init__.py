"""The command line: argument parsing and printing only; every command calls the public API."""
from twostage.cli.app import main

__all__ = ["main"]
