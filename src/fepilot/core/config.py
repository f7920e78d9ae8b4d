"""Validation shared by every configuration dataclass: unknown keys are errors naming them."""

from __future__ import annotations

import difflib
from collections.abc import Iterable, Mapping
from dataclasses import fields
from typing import Any


def check_keys(
    owner: type | str, data: Mapping[str, Any], known: Iterable[str] | None = None
) -> None:
    """Raise ``ValueError`` naming the first key of ``data`` that is not a known field.

    Parameters
    ----------
    owner : dataclass type or str
        The configuration's class (its fields are the known keys) or a name for the message.
    data : mapping
        The keys to check.
    known : iterable of str, optional
        The known keys, when ``owner`` is not a dataclass.
    """
    name = owner if isinstance(owner, str) else owner.__name__
    if known is None:
        known = (f.name for f in fields(owner))  # type: ignore[arg-type]
    names = sorted(known)
    for key in data:
        if key not in names:
            close = difflib.get_close_matches(str(key), names, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else f"; known: {', '.join(names)}"
            raise ValueError(f"unknown {name} key {key!r}{hint}")
