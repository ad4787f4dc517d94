"""``python -m dmfbench``: the same as the ``dmfbench`` command."""

from dmfbench.cli import main

main()
