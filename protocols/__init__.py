"""The built-in study files: protocols (``*.toml``), courses (``courses/``) and rigs (``rigs/``).

They ship inside the installed package (package data), so every command finds them from any
folder; ``study init DIR`` copies them into a study folder to edit.
"""

from importlib import resources
from pathlib import Path

#: Where the built-in files are (package data in an installed wheel, ``protocols/`` in a checkout).
ROOT = Path(str(resources.files(__name__)))
