"""Observa's HTTP service: FastAPI over the :mod:`core` engine (``app.main:app``)."""
