"""Figures (matplotlib). Each function returns a `Figure`; callers save it."""
