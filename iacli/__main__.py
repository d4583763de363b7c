"""``python -m iacli``: the command line."""

from iacli.cli.main import main

main()
