"""`read_json_stream`: the document json.loads reads, one array's items through a callback, from any chunking."""

import io
import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmshape.io.json_stream import JSONStreamError, read_json_stream

PATH = ("input", "data", "swarm", "drones")

scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**20, 10**20),
                    st.floats(allow_nan=False, allow_infinity=False), st.text(max_size=12))
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                       st.dictionaries(st.text(max_size=6), inner, max_size=4)),
                      max_leaves=12)


def documents():
    """A document with the array at PATH, other keys before and after it at every level."""
    def wrap(items, levels):
        node = items
        for key, (before, after) in zip(reversed(PATH), levels):
            node = {**{f"b{k}": v for k, v in before.items()}, key: node, **{f"a{k}": v for k, v in after.items()}}
        return node
    side = st.dictionaries(st.text(max_size=4), values, max_size=2)
    return st.builds(wrap, st.lists(values, max_size=6), st.lists(st.tuples(side, side), min_size=4, max_size=4))


def read(text: bytes, chunk: int, on_item=lambda k, item: (k, item)):
    return read_json_stream(io.BytesIO(text), PATH, on_item, chunk_bytes=chunk)


@settings(max_examples=150, deadline=None)
@given(documents(), st.sampled_from([1, 2, 3, 5, 17, 1 << 16]), st.booleans(), st.booleans())
def test_the_document_is_json_loads_but_for_the_array(document, chunk, ascii_only, indented):
    text = json.dumps(document, ensure_ascii=ascii_only, indent=1 if indented else None).encode()
    expected = json.loads(text)
    expected["input"]["data"]["swarm"]["drones"] = [(k, item) for k, item in
                                                    enumerate(expected["input"]["data"]["swarm"]["drones"])]
    assert read(text, chunk) == expected


@settings(max_examples=100, deadline=None)
@given(documents(), st.data())
def test_a_cut_document_is_refused(document, data):
    text = json.dumps(document).encode()
    cut = data.draw(st.integers(0, len(text) - 1))
    with pytest.raises(JSONStreamError):
        read(text[:cut].rstrip(), data.draw(st.sampled_from([1, 4, 1 << 16])))


def test_numbers_and_literals_cut_by_a_chunk_are_read_whole():
    text = b'{"input": {"data": {"swarm": {"drones": [123456789012345, -1.25e-7, true, NaN, -Infinity]}}}, "x": 10}'
    got = read(text, 1, lambda k, item: item)
    items = got["input"]["data"]["swarm"]["drones"]
    assert items[:3] == [123456789012345, -1.25e-7, True] and items[3] != items[3] and items[4] == float("-inf")
    assert got["x"] == 10


def test_items_are_handed_over_in_order_as_they_are_read():
    seen = []
    text = json.dumps({"input": {"data": {"swarm": {"drones": [{"n": k} for k in range(50)]}}}}).encode()
    got = read(text, 7, lambda k, item: seen.append((k, item["n"])) or k * 2)
    assert seen == [(k, k) for k in range(50)] and got["input"]["data"]["swarm"]["drones"] == list(range(0, 100, 2))


def test_an_error_in_the_callback_passes_through():
    def refuse(k, item):
        raise ValueError(f"drone {k + 1}: no settings")
    with pytest.raises(ValueError, match="drone 1: no settings"):
        read(b'{"input": {"data": {"swarm": {"drones": [1]}}}}', 4, refuse)


def test_a_value_off_the_path_of_another_type_is_kept():
    assert read(b'{"input": {"data": "c2hvdw=="}}', 3) == {"input": {"data": "c2hvdw=="}}
    assert read(b'{"input": {"data": {"swarm": {"drones": {"a": 1}}}}}', 3) == \
        {"input": {"data": {"swarm": {"drones": {"a": 1}}}}}
    assert read(b'[1, 2]', 3) == [1, 2]


BAD = [
    (b'{"a": [1, 2', "expecting ',' or ']' at character 11, found the end"),
    (b'{"a" 1}', "expecting ':' at character 5, found '1'"),
    (b'{"a": 1} 2', "extra data after the document at character 9"),
    (b'{"a": "x\x01"}', "Invalid control character at character 8"),
    (b'\xff{}', "not UTF-8 text near character 0"),
    (b'', "Expecting value at character 0"),
    (b'{1: 2}', "expecting a property name in double quotes at character 1, found '1'"),
]


@pytest.mark.parametrize("text,message", BAD)
def test_bad_text_is_one_line_with_the_character(text, message):
    for chunk in (1, 2, 1 << 16):
        with pytest.raises(JSONStreamError) as raised:
            read_json_stream(io.BytesIO(text), ("a",), lambda k, item: item, chunk_bytes=chunk)
        assert message in str(raised.value) and "\n" not in str(raised.value)


def test_read_ahead_gives_the_stream_in_order_then_its_error_and_restores_the_switch_interval():
    import sys

    from swarmshape.io.json_stream import ReadAhead

    class Failing:
        def __init__(self):
            self.parts = [b"ab", b"cd"]

        def read(self, size):
            if not self.parts:
                raise OSError("disk gone")
            return self.parts.pop(0)

    before = sys.getswitchinterval()
    with ReadAhead(io.BytesIO(b"x" * 10), chunk_bytes=3) as stream:
        assert sys.getswitchinterval() <= ReadAhead.SWITCH_INTERVAL_S
        assert [stream.read(), stream.read(), stream.read(), stream.read(), stream.read()] == \
            [b"xxx", b"xxx", b"xxx", b"x", b""]
    assert sys.getswitchinterval() == before
    with ReadAhead(Failing()) as stream:
        assert stream.read() + stream.read() == b"abcd"
        with pytest.raises(OSError, match="disk gone"):
            stream.read()
    with ReadAhead(io.BytesIO(b"y" * 100), chunk_bytes=1, depth=1) as stream:
        assert stream.read() == b"y"  # leaving early stops the thread
    assert sys.getswitchinterval() == before


def test_a_long_value_is_read_in_doubling_steps_not_a_chunk_at_a_time(monkeypatch):
    """A value longer than the text in hand is re-read with as much again: for a value of S bytes from a
    stream that gives one small chunk a read, the reader refills O(log S) times (not S / chunk)."""
    from swarmshape.io import json_stream

    class Trickle:  # as ReadAhead: one chunk a read, whatever is asked
        def __init__(self, data):
            self.data, self.at = data, 0

        def read(self, size):
            part = self.data[self.at:self.at + 4096]
            self.at += len(part)
            return part

    refills = []
    more = json_stream._Text.more
    monkeypatch.setattr(json_stream._Text, "more", lambda self, at_least=0: refills.append(1) or more(self, at_least))
    text = b'{"a": ["' + b"x" * (4 << 20) + b'"]}'
    assert read_json_stream(Trickle(text), ("a",), lambda k, item: len(item), chunk_bytes=4096) == {"a": [4 << 20]}
    assert len(refills) <= 2 * 12 + 8  # 4 MiB / 4 KiB = 2**10 chunks
    with pytest.raises(JSONStreamError, match="a value of more than 1000000 characters at character 7"):
        read_json_stream(Trickle(text[:-3]), ("a",), lambda k, item: item, chunk_bytes=4096, max_value_chars=10**6)


@pytest.mark.parametrize("encoding", ["utf-8-sig", "utf-16", "utf-16-le", "utf-32"])
def test_bytes_are_decoded_as_json_loads_decodes_them(encoding):
    document = {"input": {"data": {"swarm": {"drones": ["é😀", 1]}}}, "b": "\u2028"}
    text = json.dumps(document, ensure_ascii=False).encode(encoding)
    assert read(text, 3, lambda k, item: item) == json.loads(text) == document
    lone = b'{"a": "\xed\xa0\x80"}'  # a lone surrogate, UTF-8 encoded: json.loads passes it
    assert read_json_stream(io.BytesIO(lone), ("a",), lambda k, item: item) == json.loads(lone)


def test_overlapping_read_aheads_restore_the_switch_interval_once_the_last_leaves():
    import sys

    from swarmshape.io.json_stream import ReadAhead

    before = sys.getswitchinterval()
    first = ReadAhead(io.BytesIO(b"a")).__enter__()
    second = ReadAhead(io.BytesIO(b"b")).__enter__()
    first.__exit__(None, None, None)
    assert sys.getswitchinterval() <= ReadAhead.SWITCH_INTERVAL_S
    second.__exit__(None, None, None)
    assert sys.getswitchinterval() == before


@pytest.mark.parametrize("text,message", [(b'{"a": [' + b"1" * 5000 + b"]}", "4300 digits"),
                                          (b'{"b": ' + b"[" * 100000 + b"]" * 100000 + b"}", "nested too deeply")])
def test_what_the_decoder_cannot_take_is_a_stream_error(text, message):
    with pytest.raises(JSONStreamError, match=message):
        read_json_stream(io.BytesIO(text), ("a",), lambda k, item: item)
