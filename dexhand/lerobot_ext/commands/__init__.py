"""Subcommands of the ``dexhand`` CLI, one module each."""
