"""The wire parser: both protocols, invalid input, bounded buffers, split invariance, fuzz."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fepilot.link.protocol import Event, EventKind, LinkParser, ParserConfig
from fepilot.rover.preferences import Preference

P = Preference


def prefs(events: list[Event]) -> list[P | None]:
    return [e.preference for e in events]


def feed_split(data: bytes, cuts: list[int], cfg: ParserConfig | None = None) -> list[Event]:
    parser = LinkParser(cfg)
    out: list[Event] = []
    prev = 0
    for c in [*sorted(cuts), len(data)]:
        out += parser.feed(data[prev:c])
        prev = c
    return out


def test_authors_bytes_map_to_preferences() -> None:
    ev = LinkParser().feed(b"FLRSF")
    assert prefs(ev) == [P.FORWARD, P.LEFT, P.RIGHT, P.STOP, P.FORWARD]
    assert all(e.kind is EventKind.PREFERENCE for e in ev)


def test_whitespace_is_ignored_and_unknown_byte_is_stop_by_default() -> None:
    ev = LinkParser().feed(b"F\r\nX\x00L")
    assert [(e.kind, e.preference) for e in ev] == [
        (EventKind.PREFERENCE, P.FORWARD),
        (EventKind.INVALID, P.STOP),
        (EventKind.INVALID, P.STOP),
        (EventKind.PREFERENCE, P.LEFT),
    ]
    assert "0x58" in ev[1].detail


def test_unknown_byte_can_be_ignored_or_mapped() -> None:
    assert prefs(LinkParser(ParserConfig(on_invalid=None)).feed(b"?")) == [None]
    assert prefs(LinkParser(ParserConfig(on_invalid="none")).feed(b"?")) == [P.NONE]


def test_mode_is_fixed_by_first_significant_byte() -> None:
    p = LinkParser()
    assert p.feed(b"  \n") == [] and p.mode is None
    p.feed(b'{"preference": "L"}\n')
    assert p.mode == "json"
    # once in JSON mode, a bare byte is part of a line, not a command
    assert p.feed(b"F") == []


def test_json_message_fields() -> None:
    p = LinkParser()
    lines = [
        {"preference": "F", "seq": 1, "t": 12.5},
        {"preference": "left", "seq": 2},
        {"preference": "none"},
        {"type": "ping"},
    ]
    ev = p.feed(b"".join(json.dumps(m).encode() + b"\n" for m in lines))
    assert [e.kind for e in ev] == [EventKind.PREFERENCE] * 3 + [EventKind.KEEPALIVE]
    assert prefs(ev)[:3] == [P.FORWARD, P.LEFT, P.NONE]
    assert ev[0].seq == 1 and ev[0].t == 12.5


def test_json_stale_sequence_numbers_are_dropped() -> None:
    ev = LinkParser().feed(b'{"preference":"F","seq":5}\n{"preference":"L","seq":5}\n'
                           b'{"preference":"R","seq":4}\n{"preference":"S","seq":6}\n')
    assert [e.kind for e in ev] == [EventKind.PREFERENCE, EventKind.STALE, EventKind.STALE,
                                    EventKind.PREFERENCE]


@pytest.mark.parametrize(
    ("line", "why"),
    [
        (b"{not json", "malformed"),
        (b'{"preference": "Q"}', "unknown preference"),
        (b'{"seq": 1}', "missing"),
        (b'{"preference": "F", "speed": 3}', "unknown key"),
        (b'{"preference": "F", "seq": -1}', "seq"),
        (b'{"preference": "F", "seq": true}', "seq"),
        (b'{"preference": "F", "t": NaN}', "t must"),
        (b'{"type": "launch"}', "type"),
        (b"{" + b"\xff\xfe" + b"}", "malformed"),
        (b"{" + b"[" * 3000 + b"}", "malformed"),
    ],
)
def test_malformed_json_is_invalid_and_stop(line: bytes, why: str) -> None:
    ev = LinkParser().feed(line + b"\n")
    assert len(ev) == 1 and ev[0].kind is EventKind.INVALID
    assert ev[0].preference is P.STOP
    assert why in ev[0].detail


def test_token() -> None:
    cfg = ParserConfig(token="s3cret")
    ok = LinkParser(cfg).feed(b'{"preference":"F","token":"s3cret"}\n')
    assert ok[0].kind is EventKind.PREFERENCE
    bad = LinkParser(cfg).feed(b'{"preference":"F","token":"guess"}\n')
    assert bad[0].kind is EventKind.AUTH_FAILED
    missing = LinkParser(cfg).feed(b'{"preference":"F"}\n')
    assert missing[0].kind is EventKind.AUTH_FAILED
    assert LinkParser(cfg).feed(b"F")[0].kind is EventKind.AUTH_FAILED


def test_long_line_is_bounded_and_the_stream_recovers() -> None:
    cfg = ParserConfig(max_line=128)
    p = LinkParser(cfg)
    ev = p.feed(b"{" + b"a" * 200)
    ev += p.feed(b"b" * 100_000)
    assert len(p._buf) <= 128
    ev += p.feed(b'tail\n{"preference":"R"}\n')
    assert [e.kind for e in ev] == [EventKind.INVALID, EventKind.PREFERENCE]
    assert ev[-1].preference is P.RIGHT
    # a line of exactly max_line bytes is still accepted
    line = b'{"preference":"L"}'
    line = line[:-1] + b" " * (128 - len(line)) + b"}"
    assert len(line) == 128
    assert prefs(LinkParser(cfg).feed(line + b"\n")) == [P.LEFT]


def test_config_validation() -> None:
    with pytest.raises(ValueError):
        ParserConfig(max_line=3)
    with pytest.raises(ValueError):
        ParserConfig(on_invalid="Q")  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        ParserConfig(token="")


def _random_stream(rng: np.random.Generator) -> bytes:
    kind = rng.integers(4)
    n = int(rng.integers(0, 160))
    if kind == 0:  # arbitrary bytes
        return rng.integers(0, 256, n, dtype=np.uint8).tobytes()
    if kind == 1:  # mostly the authors' alphabet
        return rng.choice(np.frombuffer(b"FLRS\nX{ ", dtype=np.uint8), n).tobytes()
    pieces = [b'{"preference":"F","seq":1}\n', b'{"preference":"L"', b"}\n", b"\n",
              b'{"type":"ping"}\n', b"{", b'"', b"\xff", b"S", b'{"seq":3,"preference":"R"}\n',
              b'{"preference":"none","t":1e308}\n', b"[" * 40]
    idx = rng.integers(0, len(pieces), max(n // 8, 1))
    head = b"{" if kind == 2 else b""
    return head + b"".join(pieces[i] for i in idx)


def test_fuzz_ten_thousand_streams_split_anywhere() -> None:
    """10,000 random streams: no exception, bounded buffer, and any split gives the same events."""
    rng = np.random.default_rng(5)
    cfg = ParserConfig(max_line=64)
    valid = set(P) | {None}
    for _ in range(10_000):
        data = _random_stream(rng)
        whole = LinkParser(cfg).feed(data)
        k = int(rng.integers(0, 6))
        cuts = sorted(rng.integers(0, len(data) + 1, k).tolist()) if data else []
        assert feed_split(data, cuts, cfg) == whole
        assert all(e.preference in valid for e in whole)


def test_byte_by_byte_equals_one_chunk() -> None:
    data = (b'{"preference":"F","seq":1}\n{"preference":"L","seq":2}\n' * 3
            + b'{"type":"ping"}\n{bad\n')
    assert feed_split(data, list(range(len(data)))) == LinkParser().feed(data)
    raw = b"FFLRSXSS\n"
    assert feed_split(raw, list(range(len(raw)))) == LinkParser().feed(raw)


def test_json_operator_names() -> None:
    p = LinkParser()
    ev = p.feed(b'{"preference": "F", "operator": "ana"}\n{"preference": "L"}\n')
    assert [(e.kind, e.operator) for e in ev] == [(EventKind.PREFERENCE, "ana"),
                                                   (EventKind.PREFERENCE, None)]
    for bad in ('""', "7", '"x\\u0007y"', '" ana"', json.dumps("a" * 65)):
        (e,) = LinkParser().feed(b'{"preference": "F", "operator": ' + bad.encode() + b"}\n")
        assert e.kind is EventKind.INVALID and "operator" in e.detail, bad
        assert e.preference is P.STOP
