"""The generated-file banner of a PNG: a tEXt chunk holding the SHA-256 of the rest of the file.

Text outputs carry their body hash in a comment banner (:mod:`climbgen.codegen.render`); a PNG
carries it in a ``tEXt`` chunk with keyword ``climbgen-sha256`` right after ``IHDR``, so that
:mod:`climbgen.codegen.output` can tell a generated plot from one that was edited or is not ours.
"""

from __future__ import annotations

import hashlib
import struct
import zlib

SIGNATURE = b"\x89PNG\r\n\x1a\n"
KEYWORD = b"climbgen-sha256"


def _chunks(data: bytes) -> list[tuple[bytes, bytes]]:
    """(type, payload) of every chunk; ValueError if ``data`` is not a well-formed PNG."""
    if not data.startswith(SIGNATURE):
        raise ValueError("not a PNG")
    out, pos = [], len(SIGNATURE)
    while pos < len(data):
        if pos + 12 > len(data):
            raise ValueError("truncated chunk")
        (length,) = struct.unpack(">I", data[pos:pos + 4])
        kind = data[pos + 4:pos + 8]
        payload = data[pos + 8:pos + 8 + length]
        if len(payload) != length:
            raise ValueError("truncated chunk")
        out.append((kind, payload))
        pos += 12 + length
    return out


def _pack(chunks: list[tuple[bytes, bytes]]) -> bytes:
    body = b"".join(struct.pack(">I", len(p)) + k + p
                    + struct.pack(">I", zlib.crc32(k + p) & 0xFFFFFFFF) for k, p in chunks)
    return SIGNATURE + body


def _unstamped(chunks: list[tuple[bytes, bytes]]) -> list[tuple[bytes, bytes]]:
    return [(k, p) for k, p in chunks if not (k == b"tEXt" and p.startswith(KEYWORD + b"\0"))]


def stamp(data: bytes) -> bytes:
    """``data`` (a PNG) with its banner chunk: the SHA-256 of the PNG without that chunk."""
    chunks = _unstamped(_chunks(data))
    digest = hashlib.sha256(_pack(chunks)).hexdigest().encode()
    return _pack(chunks[:1] + [(b"tEXt", KEYWORD + b"\0" + digest)] + chunks[1:])


def hashes(data: bytes) -> tuple[str | None, str]:
    """(recorded hash or None, hash of the file without its banner chunk)."""
    try:
        chunks = _chunks(data)
    except ValueError:
        return None, ""
    recorded = None
    for k, p in chunks:
        if k == b"tEXt" and p.startswith(KEYWORD + b"\0"):
            recorded = p[len(KEYWORD) + 1:].decode("ascii", "replace")
    return recorded, hashlib.sha256(_pack(_unstamped(chunks))).hexdigest()
