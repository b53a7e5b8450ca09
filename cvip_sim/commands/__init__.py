"""Subcommands of the ``cvip-sim`` command line, one module each."""
