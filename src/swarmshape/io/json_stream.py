"""Read a large JSON document from a binary stream without holding its text: the items of one array
are handed to a callback as they are read.

:func:`read_json_stream` walks the objects on one key path (``("input", "data", "swarm", "drones")``)
and parses every other value whole with the standard library's decoder
(``json.JSONDecoder.raw_decode``, so numbers, strings, ``NaN`` and duplicate keys are read exactly as
:func:`json.loads` reads them). The array at the end of the path is not built: each item is parsed
whole and passed to ``on_item(index, item)``, and the array becomes the list of what it returns.
The text is decoded from UTF-8 in chunks of ``chunk_bytes`` (a value longer than the text in hand
reads more), so what is held is one chunk, the values off the path, and what ``on_item`` keeps.
"""

from __future__ import annotations

import codecs
import json
import queue
import re
import sys
import threading

__all__ = ["JSONStreamError", "read_json_stream", "ReadAhead", "CHUNK_BYTES"]

CHUNK_BYTES = 1 << 22
_WHITESPACE = re.compile(r"[ \t\n\r]*")
_DECODER = json.JSONDecoder()
_LONGEST_TOKEN = 16  # an error this close to the end of the text in hand may be a value cut by the chunk


class JSONStreamError(ValueError):
    """The stream is not one JSON document (one line, with the character where it fails)."""


class _Text:
    """The document's text in hand (``text[pos:]``), refilled from ``stream`` as it is consumed."""

    def __init__(self, stream, chunk_bytes: int):
        self.stream, self.chunk_bytes = stream, int(chunk_bytes)
        self.decoder = codecs.getincrementaldecoder("utf-8")()
        self.text, self.pos, self.consumed, self.ended = "", 0, 0, False
        self.longest = 0  # characters of the longest value read

    def more(self, at_least: int = 0) -> bool:
        """Read at least one more chunk (``at_least`` bytes); False at the end of the stream."""
        if self.ended:
            return False
        data = self.stream.read(max(self.chunk_bytes, at_least))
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

    def value(self):
        """The next whole value (a value that reaches the end of the text in hand is re-read with more;
        with less in hand than twice the longest value so far, more is read first)."""
        self.peek()
        if len(self.text) - self.pos < 2 * self.longest + _LONGEST_TOKEN:
            self.more()
        start = self.consumed + self.pos
        while True:
            try:
                result, end = _DECODER.raw_decode(self.text, self.pos)
            except json.JSONDecodeError as error:
                cut = error.msg.startswith("Unterminated string") or error.pos >= len(self.text) - _LONGEST_TOKEN
                if cut and self.more(len(self.text)):
                    continue  # the value goes on in the next chunk
                message = error.msg.removesuffix(" at")
                raise JSONStreamError(f"{message} at character {self.where(error.pos)}") from None
            if end > len(self.text) - _LONGEST_TOKEN and self.more(len(self.text)):
                continue  # a number may go on in the next chunk ("0" of "0.5", "1" of "1e3")
            self.pos = end
            self.longest = max(self.longest, self.consumed + end - start)
            return result


def read_json_stream(stream, path, on_item, *, chunk_bytes: int = CHUNK_BYTES):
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

    Returns
    -------
    object
        The document, as :func:`json.loads` would give it but for that array.

    Raises
    ------
    JSONStreamError
        Not one JSON document (an error raised by ``on_item`` passes through).
    """
    text = _Text(stream, chunk_bytes)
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
        items.append(on_item(len(items), text.value()))
        if text.take(",]", "',' or ']'") == "]":
            return items


class ReadAhead:
    """A binary stream read ``chunk_bytes`` at a time on a thread, ``depth`` chunks ahead: a stream
    whose reading releases the GIL (a :class:`gzip.GzipFile`: zlib inflates without it) is then read
    while its reader parses. ``read(n)`` gives the next chunk (``n`` is not needed), ``b""`` at the
    end; an error of the stream is raised there. Use as a context manager: leaving stops the thread.
    While it reads, the interpreter switches threads every :attr:`SWITCH_INTERVAL_S` (restored on
    leaving)."""

    #: The interpreter's thread switch interval while reading ahead, s: zlib takes the GIL back after
    #: each output block it fills, and at the default 5 ms it waits most of the time.
    SWITCH_INTERVAL_S = 0.0002

    def __init__(self, stream, chunk_bytes: int = CHUNK_BYTES, depth: int = 2):
        self._switch = sys.getswitchinterval()
        sys.setswitchinterval(min(self._switch, self.SWITCH_INTERVAL_S))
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
        sys.setswitchinterval(self._switch)
        return False
