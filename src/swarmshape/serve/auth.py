"""API keys for ``swarmshape serve``: the file, its rules, and the constant-time check.

The plugin sends its key in ``X-Skybrush-API-Key`` and accepts only keys of ``[a-zA-Z0-9-_.]``
(``_API_KEY_REGEXP`` in ``sbstudio/api/studio.py``, skybrush-io/studio-blender). The key file has one
key per line; blank lines and everything after a ``#`` are ignored. A file that is missing,
unreadable, holds no key, or a key outside the alphabet is a :class:`KeyFileError` (one line naming
the file and line). :meth:`ApiKeys.reload` re-reads the file (on SIGHUP) and keeps the old keys
when the new file is bad. :meth:`ApiKeys.accepts` compares the given key with every key with
``hmac.compare_digest``, always all of them, so the time it takes does not tell how much matched.
"""

from __future__ import annotations

import hmac
import re
from pathlib import Path

__all__ = ["ApiKeys", "KeyFileError", "KEY_HEADER", "read_key_file"]

KEY_HEADER = "X-Skybrush-API-Key"
_KEY = re.compile(r"[a-zA-Z0-9\-_.]+")
MAX_KEY_FILE_BYTES = 1 << 20


class KeyFileError(ValueError):
    """A key file that cannot be used (one line)."""


def read_key_file(path) -> tuple[bytes, ...]:
    """The keys of ``path`` (module docstring), as bytes."""
    path = Path(path)
    try:
        with path.open("rb") as handle:  # read bounded: a device (/dev/zero) has no size to check first
            data = handle.read(MAX_KEY_FILE_BYTES + 1)
        if len(data) > MAX_KEY_FILE_BYTES:
            raise KeyFileError(f"{path}: larger than {MAX_KEY_FILE_BYTES} bytes; not a key file")
        text = data.decode("utf-8")
    except FileNotFoundError:
        raise KeyFileError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as error:
        raise KeyFileError(f"{path}: cannot be read ({type(error).__name__}: {error})") from None
    keys = []
    for number, line in enumerate(text.splitlines(), start=1):
        key = line.split("#", 1)[0].strip()
        if not key:
            continue
        if not _KEY.fullmatch(key):
            raise KeyFileError(f"{path}: line {number}: a key may hold only letters, digits and - _ . "
                               "(the characters Skybrush Studio for Blender sends)")
        keys.append(key.encode("ascii"))
    if not keys:
        raise KeyFileError(f"{path}: holds no key (one key per line; # starts a comment)")
    return tuple(dict.fromkeys(keys))


class ApiKeys:
    """The keys of a key file, re-readable."""

    def __init__(self, path):
        self.path = Path(path)
        self.keys = read_key_file(self.path)

    def reload(self) -> str:
        """Re-read the file; a bad file keeps the current keys. Returns one line saying which."""
        try:
            self.keys = read_key_file(self.path)
        except KeyFileError as error:
            return f"swarmshape serve: key file not reloaded, the {len(self.keys)} keys in use stay: {error}"
        return f"swarmshape serve: {len(self.keys)} API keys loaded from {self.path}"

    def accepts(self, given: str | None) -> bool:
        if given is None:
            return False
        candidate = given.encode("utf-8", "surrogateescape")
        found = False
        for key in self.keys:
            found |= hmac.compare_digest(candidate, key)
        return found
