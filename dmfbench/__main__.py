"""``python -m dmfbench``: the same as the ``dmfbench`` command."""

from .cli import main

main()
