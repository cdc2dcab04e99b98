"""One module per ``dexroll`` subcommand (see :mod:`dexroll.cli`), plus shared flag parsers."""
