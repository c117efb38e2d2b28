"""Placeholder: the quality service (FastAPI) arrives with its own issue."""
