"""The ``iacli`` command line (typer). Commands parse arguments, call the library and
format output; :class:`~iacli.errors.IacliError` becomes one line on stderr, exit 2."""
