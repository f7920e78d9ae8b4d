"""Validation shared by every configuration dataclass: unknown keys are errors naming them."""

from __future__ import annotations

import difflib
import math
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


def check_finite_numbers(obj: object, names: Iterable[str] | None = None) -> None:
    """Raise ``ValueError`` naming the first field of the dataclass ``obj`` (or of ``names``)
    that is not a finite int or float."""
    owner = type(obj).__name__
    if names is None:
        names = (f.name for f in fields(obj))  # type: ignore[arg-type]
    for name in names:
        v = getattr(obj, name)
        if not isinstance(v, int | float) or not math.isfinite(v):
            raise ValueError(f"{owner}.{name} must be a finite number, got {v!r}")
