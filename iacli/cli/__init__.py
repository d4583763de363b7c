"""The ``iacli`` command line (typer): :mod:`.main` merges one module per command; commands
parse arguments, call the library and format output. Exceptions become one line on stderr
and the exit code of their class (:mod:`.exits`, :mod:`iacli.errors`)."""
