"""``python -m dmfbench.cli``: the same as the ``dmfbench`` command."""

from dmfbench.cli import main

main()
