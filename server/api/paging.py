"""Listings a page at a time: `limit` and an opaque `cursor` (the `next_cursor` of
the page before; a whole number inside, but clients pass it on as given)."""

from __future__ import annotations

from typing import Annotated

from fastapi import Query

Cursor = Annotated[str | None, Query(min_length=1, max_length=18, pattern="^[0-9]+$",
                                     description="the next_cursor of the page before")]


def cursor_value(text: str | None) -> int | None:
    """The cursor's number, None for the first page; a ValueError (422) for one not given out."""
    if text is None:
        return None
    if not text.isdigit() or len(text) > 18:
        raise ValueError(f"cursor {text!r}: pass the next_cursor of the page before, as it was given")
    return int(text)
