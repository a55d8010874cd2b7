"""Fixtures for the lockstep clock's tests (none beyond tests/conftest.py's yet)."""
