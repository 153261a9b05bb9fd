"""The built-in study files: protocols (``*.toml``), courses (``courses/``) and rigs (``rigs/``).

They ship inside the installed package (package data), so every command finds them from any
folder; ``study init DIR`` copies them into a study folder to edit.
"""
