"""Subcommands of ``rhex-robot``, one module each."""
