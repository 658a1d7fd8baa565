"""Bundled, runnable examples."""
