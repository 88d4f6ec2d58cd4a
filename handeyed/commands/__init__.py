"""One module per ``handeyed`` subcommand (see :mod:`handeyed.cli`)."""
