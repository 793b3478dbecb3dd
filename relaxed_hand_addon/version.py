"""The add-on's version: the same as blender_manifest.toml and pyproject.toml (a test checks).
A module of its own, importing nothing, so that every layer can read it."""

__version__ = "0.1.0"
