"""Pydantic request/response families, one module per resource (units in every description)."""
