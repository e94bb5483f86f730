"""Read a large JSON document from a binary stream without holding its text: the items of one array
are handed to a callback as they are read.

:func:`read_json_stream` walks the objects on one key path (``("input", "data", "swarm", "drones")``)
and parses every other value whole with the standard library's decoder
(``json.JSONDecoder.raw_decode``, so numbers, strings, ``NaN`` and duplicate keys are read exactly as
:func:`json.loads` reads them). The array at the end of the path is not built: each item is parsed
whole and passed to ``on_item(index, item)``, and the array becomes the list of what it returns.
The text is decoded in chunks of ``chunk_bytes`` (UTF-8, -16 or -32 found from the first bytes and
lone surrogates passed, as :func:`json.loads` decodes bytes; a value longer than the text in hand
reads as much again), so what is held is a chunk or two, the longest value, the values off the
path, and what ``on_item`` keeps. A key of the path given twice is walked both times (its items
handed over both times); the document keeps the last, as :func:`json.loads` does.
"""

from __future__ import annotations

import codecs
import json
import queue
import re
import sys
import threading

__all__ = ["JSONStreamError", "read_json_stream", "ReadAhead", "CHUNK_BYTES", "MAX_VALUE_CHARS"]

CHUNK_BYTES = 1 << 22
MAX_VALUE_CHARS = 1 << 28  # one value (a drone, a media file in base64) longer than this is refused
_WHITESPACE = re.compile(r"[ \t\n\r]*")
_DECODER = json.JSONDecoder()
_LONGEST_TOKEN = 16  # an error this close to the end of the text in hand may be a value cut by the chunk


class JSONStreamError(ValueError):
    """The stream is not one JSON document (one line, with the character where it fails)."""


class _Text:
    """The document's text in hand (``text[pos:]``), refilled from ``stream`` as it is consumed."""

    def __init__(self, stream, chunk_bytes: int, max_value_chars: int = MAX_VALUE_CHARS):
        self.stream, self.chunk_bytes, self.max_value_chars = stream, int(chunk_bytes), int(max_value_chars)
        self.decoder = None  # chosen from the first bytes, as json.loads chooses for bytes
        self.text, self.pos, self.consumed, self.ended = "", 0, 0, False
        self.longest = 0  # characters of the longest item of the array read

    def _read(self, at_least: int) -> bytes:
        """At least ``at_least`` bytes (fewer only at the end), joined once."""
        parts, size = [], 0
        while size < at_least:
            data = self.stream.read(at_least - size)
            if not data:
                break
            parts.append(data)
            size += len(data)
        return b"".join(parts)

    def more(self, at_least: int = 0) -> bool:
        """Read at least one more chunk (``at_least`` bytes); False at the end of the stream."""
        if self.ended:
            return False
        data = self._read(max(self.chunk_bytes, at_least, 4 if self.decoder is None else 0))
        if self.decoder is None:
            encoding = json.detect_encoding(data[:4]) if data else "utf-8"
            self.decoder = codecs.getincrementaldecoder(encoding)("surrogatepass")
        try:
            tail = self.decoder.decode(data, final=not data)
        except UnicodeDecodeError as error:
            raise JSONStreamError(f"not UTF-8 text near character {self.consumed + len(self.text)} ({error.reason})") \
                from None
        self.ended = not data
        self.consumed += self.pos
        self.text = self.text[self.pos:] + tail
        self.pos = 0
        return True

    def where(self, pos: int | None = None) -> int:
        return self.consumed + (self.pos if pos is None else pos)

    def peek(self) -> str:
        """The next character that is not white space ('' at the end), not consumed."""
        while True:
            self.pos = _WHITESPACE.match(self.text, self.pos).end()
            if self.pos < len(self.text) or not self.more():
                return self.text[self.pos:self.pos + 1]

    def take(self, allowed: str, what: str) -> str:
        char = self.peek()
        if not char or char not in allowed:
            found = repr(char) if char else "the end"
            raise JSONStreamError(f"expecting {what} at character {self.where()}, found {found}")
        self.pos += 1
        return char

    def value(self, item: bool = False):
        """The next whole value (a value that reaches the end of the text in hand is re-read with as
        much again; before an ``item`` of the array, with less in hand than twice the longest item so
        far, more is read first, so that items are seldom cut)."""
        self.peek()
        if item and len(self.text) - self.pos < 2 * self.longest + _LONGEST_TOKEN:
            self.more(2 * self.longest)
        start = self.consumed + self.pos
        while True:
            try:
                result, end = _DECODER.raw_decode(self.text, self.pos)
            except RecursionError:
                raise JSONStreamError(f"nested too deeply at character {self.where()}") from None
            except json.JSONDecodeError as error:
                cut = error.msg.startswith("Unterminated string") or error.pos >= len(self.text) - _LONGEST_TOKEN
                if cut and self.consumed + len(self.text) - start > self.max_value_chars:
                    raise JSONStreamError(f"a value of more than {self.max_value_chars} characters at character "
                                          f"{start}") from None
                if cut and self.more(len(self.text)):
                    continue  # the value goes on in the next chunk
                message = error.msg.removesuffix(" at")
                raise JSONStreamError(f"{message} at character {self.where(error.pos)}") from None
            except ValueError as error:  # an integer past the interpreter's digit limit
                raise JSONStreamError(f"{str(error).split(';')[0]} at character {self.where()}") from None
            if end > len(self.text) - _LONGEST_TOKEN and self.more(len(self.text)):
                continue  # a number may go on in the next chunk ("0" of "0.5", "1" of "1e3")
            self.pos = end
            if item:
                self.longest = max(self.longest, self.consumed + end - start)
            return result


def read_json_stream(stream, path, on_item, *, chunk_bytes: int = CHUNK_BYTES, max_value_chars: int = MAX_VALUE_CHARS):
    """The JSON document of a binary ``stream``, the array at ``path`` replaced by ``on_item``'s results.

    Parameters
    ----------
    stream : binary file-like
        ``read(n)`` gives UTF-8 bytes (for instance a :class:`gzip.GzipFile`).
    path : sequence of str
        Keys from the top-level object to the array; a value on the path that is not an object (or,
        at the end, not an array) is read whole and left as it is.
    on_item : callable
        ``on_item(index, item)``: called for each item of the array in order, as soon as it is read.
    chunk_bytes : int
        Bytes read at a time.
    max_value_chars : int
        Longest single value (a string, or an item of the array) read: past it, JSONStreamError
        (so that an unterminated string is refused before it fills the memory).

    Returns
    -------
    object
        The document, as :func:`json.loads` would give it but for that array.

    Raises
    ------
    JSONStreamError
        Not one JSON document (an error raised by ``on_item`` passes through).
    """
    text = _Text(stream, chunk_bytes, max_value_chars)
    result = _walk(text, tuple(path), on_item)
    if text.peek():
        raise JSONStreamError(f"extra data after the document at character {text.where()}")
    return result


def _walk(text: _Text, path: tuple, on_item):
    first = text.peek()
    if not path:
        return _items(text, on_item) if first == "[" else text.value()
    if first != "{":
        return text.value()
    text.take("{", "'{'")
    result = {}
    if text.peek() == "}":
        text.take("}", "'}'")
        return result
    while True:
        if text.peek() != '"':
            text.take('"', "a property name in double quotes")
        key = text.value()
        text.take(":", "':'")
        result[key] = _walk(text, path[1:], on_item) if key == path[0] else text.value()
        if text.take(",}", "',' or '}'") == "}":
            return result


def _items(text: _Text, on_item) -> list:
    text.take("[", "'['")
    items = []
    if text.peek() == "]":
        text.take("]", "']'")
        return items
    while True:
        items.append(on_item(len(items), text.value(item=True)))
        if text.take(",]", "',' or ']'") == "]":
            return items


class ReadAhead:
    """A binary stream read ``chunk_bytes`` at a time on a thread, ``depth`` chunks ahead: a stream
    whose reading releases the GIL (a :class:`gzip.GzipFile`: zlib inflates without it) is then read
    while its reader parses. ``read(n)`` gives the next chunk (``n`` is not needed), ``b""`` at the
    end; an error of the stream is raised there. Use as a context manager: leaving stops the thread.
    While any reads, the interpreter switches threads every :attr:`SWITCH_INTERVAL_S` (the last to
    leave restores the interval)."""

    #: The interpreter's thread switch interval while reading ahead, s: zlib takes the GIL back after
    #: each output block it fills, and at the default 5 ms it waits most of the time.
    SWITCH_INTERVAL_S = 0.0002

    _readers = 0  # ReadAheads open in this process: the last to leave restores the switch interval
    _switch = None
    _lock = threading.Lock()

    def __init__(self, stream, chunk_bytes: int = CHUNK_BYTES, depth: int = 2):
        with ReadAhead._lock:
            if ReadAhead._readers == 0:
                ReadAhead._switch = sys.getswitchinterval()
                sys.setswitchinterval(min(ReadAhead._switch, self.SWITCH_INTERVAL_S))
            ReadAhead._readers += 1
        self._chunks: queue.Queue = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._ended = False
        self._thread = threading.Thread(target=self._fill, args=(stream, int(chunk_bytes)), daemon=True,
                                        name="swarmshape-read-ahead")
        self._thread.start()

    def _put(self, item) -> bool:
        while not self._stop.is_set():
            try:
                self._chunks.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def _fill(self, stream, chunk_bytes: int) -> None:
        try:
            while True:
                data = stream.read(chunk_bytes)
                if not self._put(data) or not data:
                    return
        except BaseException as error:  # noqa: BLE001 — raised in the reader's thread
            self._put(error)

    def read(self, size: int = -1) -> bytes:
        if self._ended:
            return b""
        item = self._chunks.get()
        if isinstance(item, BaseException):
            self._ended = True
            raise item
        self._ended = not item
        return item

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        with ReadAhead._lock:
            ReadAhead._readers -= 1
            if ReadAhead._readers == 0:
                sys.setswitchinterval(ReadAhead._switch)
        return False
