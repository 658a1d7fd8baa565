"""Parsing helpers shared by the commands."""

from __future__ import annotations


def parse_value(text: str) -> float | int | bool | str:
    """``"3"`` -> 3, ``"2.5e6"`` -> 2.5e6, ``"true"`` -> True, anything else stays a string."""
    lowered = text.strip().lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return text


def parse_assignments(items: list[str]) -> dict[str, float | int | bool | str]:
    """``["a=1", "b=x"]`` -> ``{"a": 1, "b": "x"}``; ValueError naming the item when there is no ``=``."""
    out = {}
    for item in items:
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise ValueError(f"'{item}' is not of the form NAME=VALUE")
        out[key.strip()] = parse_value(value)
    return out
