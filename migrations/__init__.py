"""Numbered, idempotent migrations (``NNNN_name.py``, each with ``DESCRIPTION`` and ``up(db)``).

They own every index; applied ones are recorded in the ``migrations`` collection.
"""
