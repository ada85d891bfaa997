"""One module per validation case (see validation/__init__.py)."""
