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
