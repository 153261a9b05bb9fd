"""``python -m study``: the same as the ``study`` command."""

from study.launch import main

main()
