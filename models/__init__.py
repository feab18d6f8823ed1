"""Pydantic schemas: wire formats (``*In``/``*Public``) and stored documents (``*Doc``)."""
