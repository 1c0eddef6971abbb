"""The ``canonnav`` command-line front door: it collects every package's subcommands and stands above them all."""

from .main import COMMANDS, Command, export_main, main

__all__ = ["COMMANDS", "Command", "export_main", "main"]
