"""The shipped scenes, their JSON Schema and the shipped studies (package data).

This folder is installed as the package ``qhcore.static_scenes`` (see pyproject.toml) and is
read only through :func:`qhcore.scene.shipped_dir` (``importlib.resources``).
"""
