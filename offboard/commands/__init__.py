"""Subcommands of ``rhex-codesign``, one module each."""
