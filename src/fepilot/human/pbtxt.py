"""A small reader of the protobuf text format, enough for MediaPipe's landmark fixtures.

MediaPipe's test data (``NormalizedLandmarkList`` and ``LandmarksDetectionResult`` in
``mediapipe/tasks/testdata/vision``) is written in protobuf text format::

    classifications { classification { score: 1.0 label: "Right" } }
    landmarks { landmark { x: 0.47 y: 0.66 z: -3.3e-07 } ... }
    world_landmarks { landmark { ... } ... }

:func:`parse_text_proto` turns such text into nested dictionaries in which every field maps to
the *list* of its values (a field may repeat), and :func:`read_landmark_fixture` extracts the
arrays a test needs.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

__all__ = ["LandmarkFixture", "parse_text_proto", "read_landmark_fixture"]

Message = dict[str, list["Value"]]
Value = float | int | str | bool | Message

_TOKEN = re.compile(
    r"""\s*(?:
        (?P<comment>\#[^\n]*)
      | (?P<string>"(?:[^"\\]|\\.)*"|'(?:[^'\\]|\\.)*')
      | (?P<punct>[{}:<>;,\[\]])
      | (?P<word>[A-Za-z_][A-Za-z0-9_.]*
               |[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?[fF]?|[-+]?inf|nan)
    )""",
    re.VERBOSE,
)


def _tokens(text: str) -> list[tuple[str, str]]:
    out: list[tuple[str, str]] = []
    pos = 0
    text = text.rstrip()
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if m is None or m.end() == pos:
            raise ValueError(f"protobuf text: cannot read {text[pos:pos + 20]!r} at offset {pos}")
        pos = m.end()
        kind = m.lastgroup
        assert kind is not None
        if kind != "comment":
            out.append((kind, m.group(kind)))
    return out


def _scalar(kind: str, tok: str) -> Value:
    if kind == "string":
        return bytes(tok[1:-1], "utf-8").decode("unicode_escape")
    if tok in ("true", "True"):
        return True
    if tok in ("false", "False"):
        return False
    try:
        return int(tok)
    except ValueError:
        pass
    try:
        return float(tok.rstrip("fF"))
    except ValueError:
        return tok  # an enum value name


def parse_text_proto(text: str) -> Message:
    """Parse protobuf text format into nested dictionaries of lists.

    Parameters
    ----------
    text : str
        The message in protobuf text format.

    Returns
    -------
    dict
        Field name -> list of values; a value is a scalar or a nested dictionary.

    Raises
    ------
    ValueError
        On unbalanced braces or unreadable tokens.
    """
    toks = _tokens(text)
    root: Message = {}
    stack: list[tuple[Message, str]] = []
    current = root
    i = 0
    while i < len(toks):
        kind, tok = toks[i]
        if kind == "punct" and tok in "}>":
            if not stack:
                raise ValueError("protobuf text: unbalanced closing brace")
            current = stack.pop()[0]
            i += 1
            continue
        if kind == "punct" and tok in ";,":
            i += 1
            continue
        if kind != "word":
            raise ValueError(f"protobuf text: expected a field name, got {tok!r}")
        name = tok
        i += 1
        colon = i < len(toks) and toks[i] == ("punct", ":")
        if colon:
            i += 1
        if i >= len(toks):
            raise ValueError(f"protobuf text: field {name!r} has no value")
        kind, tok = toks[i]
        if kind == "punct" and tok in "{<":
            child: Message = {}
            current.setdefault(name, []).append(child)
            stack.append((current, name))
            current = child
        elif kind in ("word", "string") and colon:
            current.setdefault(name, []).append(_scalar(kind, tok))
        else:
            raise ValueError(f"protobuf text: bad value {tok!r} for field {name!r}")
        i += 1
    if stack:
        raise ValueError("protobuf text: unclosed brace")
    return root


@dataclass(frozen=True)
class LandmarkFixture:
    """One hand of a MediaPipe landmark fixture.

    Attributes
    ----------
    landmarks : ndarray, shape (21, 3)
        Normalized image landmarks (x, y in [0, 1] of the image; z relative depth; 0 if absent).
    world_landmarks : ndarray, shape (21, 3) or None
        Metric landmarks (metres, hand-centred), if the fixture has them.
    handedness : str or None
        ``"Left"`` or ``"Right"`` as MediaPipe labelled it, if present.
    score : float or None
        The handedness score, if present.
    """

    landmarks: NDArray[np.float64]
    world_landmarks: NDArray[np.float64] | None
    handedness: str | None
    score: float | None


def _points(msg: Message) -> NDArray[np.float64]:
    pts = []
    for lm in msg.get("landmark", []):
        assert isinstance(lm, dict)
        pts.append([float(lm.get(k, [0.0])[0]) for k in ("x", "y", "z")])  # type: ignore[arg-type]
    arr = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
    if arr.shape[0] != 21:
        raise ValueError(f"a hand has 21 landmarks, the fixture has {arr.shape[0]}")
    return arr


def read_landmark_fixture(path: str | Path) -> LandmarkFixture:
    """Read a ``NormalizedLandmarkList`` or ``LandmarksDetectionResult`` text fixture.

    Parameters
    ----------
    path : str or Path
        A ``.pbtxt`` / ``.prototxt`` file.
    """
    msg = parse_text_proto(Path(path).read_text(encoding="utf-8"))
    if "landmarks" in msg:  # LandmarksDetectionResult
        body = msg["landmarks"][0]
        assert isinstance(body, dict)
        lms = _points(body)
        world = None
        if "world_landmarks" in msg:
            wbody = msg["world_landmarks"][0]
            assert isinstance(wbody, dict)
            world = _points(wbody)
    else:  # a bare NormalizedLandmarkList
        lms, world = _points(msg), None
    hand: str | None = None
    score: float | None = None
    for cl in msg.get("classifications", []):
        assert isinstance(cl, dict)
        for c in cl.get("classification", []):
            assert isinstance(c, dict)
            if "label" in c:
                hand = str(c["label"][0])
                score = float(c.get("score", [1.0])[0])  # type: ignore[arg-type]
                break
    return LandmarkFixture(lms, world, hand, score)
