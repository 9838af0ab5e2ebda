"""Pydantic API schemas (kept apart from the tables in backend.models)."""
