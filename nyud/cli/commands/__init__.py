"""One module per ``nyud`` subcommand (see :mod:`nyud.cli` for the protocol)."""
