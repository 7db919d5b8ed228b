"""Subcommands of ``rhex-hil``, one module each."""
