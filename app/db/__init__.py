"""Persistence: SQLAlchemy 2 models, sessions and repositories (behind keyword-only functions)."""
