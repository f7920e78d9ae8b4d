"""A small YAML subset reader for calibration files (no PyYAML needed).

Duckietown's calibration files (ROS ``camera_info`` intrinsics, extrinsics with a
``homography``) use block mappings, flow lists (possibly over several lines), block
lists (``- value``), scalars and comments. That subset is read here; anything else
(anchors, tags, multi-document streams, block scalars) raises ``ValueError`` naming the
line, rather than being guessed.
"""

from __future__ import annotations

import re
from typing import Any

_NUMBER = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


def _scalar(text: str, lineno: int) -> Any:
    text = text.strip()
    if text == "" or text in ("~", "null", "Null", "NULL"):
        return None
    if text[0] in "&*!|>":
        raise ValueError(f"line {lineno}: unsupported YAML construct {text[:20]!r}")
    if len(text) >= 2 and text[0] == text[-1] and text[0] in "'\"":
        return text[1:-1]
    if text in ("true", "True", "TRUE"):
        return True
    if text in ("false", "False", "FALSE"):
        return False
    if _NUMBER.match(text):
        return float(text) if any(c in text for c in ".eE") else int(text)
    if text.lower() in (".nan", ".inf", "-.inf", "+.inf"):
        return float(text.replace(".", ""))
    return text


def _strip_comment(line: str) -> str:
    quote = ""
    for i, c in enumerate(line):
        if quote:
            if c == quote:
                quote = ""
        elif c in "'\"":
            quote = c
        elif c == "#" and (i == 0 or line[i - 1] in " \t"):
            return line[:i]
    return line


def _flow(text: str, lineno: int) -> list[Any]:
    inner = text.strip()[1:-1]
    if "[" in inner or "{" in inner:
        raise ValueError(f"line {lineno}: nested flow collections are not supported")
    items = [p for p in (s.strip() for s in inner.split(",")) if p != ""]
    return [_scalar(p, lineno) for p in items]


def loads(text: str) -> dict[str, Any]:
    """Parse the YAML subset; the top level must be a mapping.

    Parameters
    ----------
    text : str
        File contents.

    Returns
    -------
    dict
        Nested dicts, lists, ints, floats, bools, strings and None.
    """
    lines: list[tuple[int, int, str]] = []  # (lineno, indent, content)
    pending = ""
    start = indent = 0
    for lineno, raw in enumerate(text.splitlines(), 1):
        if raw.strip() in ("---", "...") and not pending:
            continue
        line = _strip_comment(raw).rstrip()
        if pending:  # continuation of a multi-line flow list
            pending += " " + line.strip()
            if pending.count("[") == pending.count("]"):
                lines.append((start, indent, pending))
                pending = ""
            continue
        if not line.strip():
            continue
        if "\t" in raw[: len(raw) - len(raw.lstrip())]:
            raise ValueError(f"line {lineno}: tabs are not allowed for indentation")
        indent = len(line) - len(line.lstrip())
        content = line.strip()
        if content.count("[") > content.count("]"):
            pending, start = content, lineno
            continue
        lines.append((lineno, indent, content))
    if pending:
        raise ValueError(f"line {start}: unterminated flow list")
    value, pos = _block(lines, 0, 0)
    if pos != len(lines):
        raise ValueError(f"line {lines[pos][0]}: unexpected indentation")
    if not isinstance(value, dict):
        raise ValueError("the top level of a calibration file must be a mapping")
    return value


def _value(content: str, lineno: int) -> Any:
    content = content.strip()
    if content.startswith("["):
        if not content.endswith("]"):
            raise ValueError(f"line {lineno}: malformed flow list")
        return _flow(content, lineno)
    if content.startswith("{"):
        raise ValueError(f"line {lineno}: flow mappings are not supported")
    return _scalar(content, lineno)


def _block(lines: list[tuple[int, int, str]], pos: int, indent: int) -> tuple[Any, int]:
    if pos >= len(lines):
        return None, pos
    lineno, ind, content = lines[pos]
    if content.startswith("- ") or content == "-":
        out_list: list[Any] = []
        while pos < len(lines) and lines[pos][1] == ind and lines[pos][2].startswith("-"):
            lineno, _, content = lines[pos]
            item = content[1:].strip()
            if ":" in item and not item.startswith("["):
                raise ValueError(f"line {lineno}: mappings inside lists are not supported")
            if item == "":
                child, pos = _block(lines, pos + 1, ind + 1)
                out_list.append(child)
            else:
                out_list.append(_value(item, lineno))
                pos += 1
        return out_list, pos
    out: dict[str, Any] = {}
    while pos < len(lines) and lines[pos][1] == ind:
        lineno, _, content = lines[pos]
        key, sep, rest = content.partition(":")
        if not sep or (rest and not rest.startswith((" ", "\t"))):
            raise ValueError(f"line {lineno}: expected 'key: value', got {content!r}")
        key = key.strip().strip("'\"")
        if key in out:
            raise ValueError(f"line {lineno}: duplicate key {key!r}")
        pos += 1
        if rest.strip() == "":
            if pos < len(lines) and (
                lines[pos][1] > ind or (lines[pos][1] == ind and lines[pos][2].startswith("-"))
            ):
                out[key], pos = _block(lines, pos, lines[pos][1])
            else:
                out[key] = None
        else:
            out[key] = _value(rest, lineno)
    if pos < len(lines) and lines[pos][1] > ind:
        raise ValueError(f"line {lines[pos][0]}: unexpected indentation")
    return out, pos
