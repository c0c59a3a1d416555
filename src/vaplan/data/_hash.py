"""Vectorised content hashes of event rows (the store's ``row_hash``: a row's identity for dedup).

Each row is encoded canonically as bytes and hashed with MurmurHash3 x64 128 (Austin Appleby's
public-domain algorithm, seed 0), compiled with Numba over the whole table at once.

Canonical encoding (injective for a fixed column list): every column of
:data:`~vaplan.data.schema.COLUMNS` in order, joined by the byte ``0xFF``; text as its UTF-8 bytes,
integers in decimal, floats in their shortest round-trip decimal form (pyarrow's float-to-text
cast: ``0.1``, ``1``, ``-0``, ``1e+300``), nulls as the single byte ``0xFE``. Neither ``0xFF`` nor
``0xFE`` can occur in UTF-8, so no two different rows share an encoding; a collision of the 128-bit
hash (the only way a new row could be taken for a stored one) has probability about
``n**2 / 2**129`` for ``n`` stored rows.
"""

from __future__ import annotations

from typing import Any

import numba as nb
import numpy as np

from vaplan.errors import require

__all__ = ["HASH_VERSION", "canonical_rows", "murmur3_128", "row_hashes"]

#: Bumped whenever the encoding or the hash changes (stored in the store's ``meta`` table).
HASH_VERSION = "murmur3_128/v1"

_JIT: dict[str, Any] = {"cache": True, "nogil": True, "boundscheck": False}


@nb.njit(inline="always", **_JIT)
def _rotl(x, r):
    return (x << np.uint64(r)) | (x >> np.uint64(64 - r))


@nb.njit(inline="always", **_JIT)
def _fmix(k):
    k ^= k >> np.uint64(33)
    k *= np.uint64(0xFF51AFD7ED558CCD)
    k ^= k >> np.uint64(33)
    k *= np.uint64(0xC4CEB9FE1A85EC53)
    k ^= k >> np.uint64(33)
    return k


@nb.njit(inline="always", **_JIT)
def _load64(data, p):
    v = np.uint64(0)
    for j in range(8):
        v |= np.uint64(data[p + j]) << np.uint64(8 * j)
    return v


@nb.njit(**_JIT)
def _murmur_rows(data, offsets, out):
    """``out[i]`` (two uint64, little-endian halves) = MurmurHash3_x64_128(data[offsets[i]:offsets[i+1]])."""
    c1 = np.uint64(0x87C37B91114253D5)
    c2 = np.uint64(0x4CF5AD432745937F)
    for i in range(offsets.shape[0] - 1):
        p0 = offsets[i]
        length = offsets[i + 1] - p0
        h1 = np.uint64(0)
        h2 = np.uint64(0)
        nblocks = length // 16
        for b in range(nblocks):
            p = p0 + 16 * b
            k1 = _load64(data, p)
            k2 = _load64(data, p + 8)
            k1 *= c1
            k1 = _rotl(k1, 31)
            k1 *= c2
            h1 ^= k1
            h1 = _rotl(h1, 27)
            h1 += h2
            h1 = h1 * np.uint64(5) + np.uint64(0x52DCE729)
            k2 *= c2
            k2 = _rotl(k2, 33)
            k2 *= c1
            h2 ^= k2
            h2 = _rotl(h2, 31)
            h2 += h1
            h2 = h2 * np.uint64(5) + np.uint64(0x38495AB5)
        tail = p0 + 16 * nblocks
        rem = length & 15
        k1 = np.uint64(0)
        k2 = np.uint64(0)
        for j in range(rem - 1, 7, -1):  # bytes 15..8 of the tail
            k2 ^= np.uint64(data[tail + j]) << np.uint64(8 * (j - 8))
        if rem > 8:
            k2 *= c2
            k2 = _rotl(k2, 33)
            k2 *= c1
            h2 ^= k2
        for j in range(min(rem, 8) - 1, -1, -1):  # bytes 7..0
            k1 ^= np.uint64(data[tail + j]) << np.uint64(8 * j)
        if rem > 0:
            k1 *= c1
            k1 = _rotl(k1, 31)
            k1 *= c2
            h1 ^= k1
        h1 ^= np.uint64(length)
        h2 ^= np.uint64(length)
        h1 += h2
        h2 += h1
        h1 = _fmix(h1)
        h2 = _fmix(h2)
        h1 += h2
        h2 += h1
        out[i, 0] = h1
        out[i, 1] = h2


def murmur3_128(data: bytes | np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """MurmurHash3 x64 128 of each slice ``data[offsets[i]:offsets[i+1]]``: an (n, 16) uint8 array
    holding the 16-byte digests (h1 then h2, little-endian, as the reference C code writes them)."""
    buf = np.frombuffer(data, dtype=np.uint8) if not isinstance(data, np.ndarray) else data
    offs = np.ascontiguousarray(offsets, dtype=np.int64)
    out = np.empty((max(len(offs) - 1, 0), 2), dtype=np.uint64)
    if len(out):
        _murmur_rows(buf, offs, out)
    return out.astype("<u8", copy=False).view(np.uint8).reshape(-1, 16)


def canonical_rows(table, columns):
    """The canonical encoding of each row (a pyarrow binary array; see the module docstring)."""
    pa = require("pyarrow", "data")
    pc = require("pyarrow.compute", "data")
    parts = []
    for c in columns:
        a = table.column(c)
        if not (pa.types.is_string(a.type) or pa.types.is_large_string(a.type)):
            a = pc.cast(a, pa.string())
        parts.append(pc.cast(a, pa.large_binary()))
    sep = pa.scalar(b"\xff", pa.large_binary())
    return pc.binary_join_element_wise(*parts, sep, null_handling="replace", null_replacement=b"\xfe").combine_chunks()


def row_hashes(table, columns) -> np.ndarray:
    """Content hash of every row of ``table`` over ``columns``: an (n, 16) uint8 array."""
    n = table.num_rows
    if n == 0:
        return np.zeros((0, 16), dtype=np.uint8)
    j = canonical_rows(table, columns)
    offsets = np.frombuffer(j.buffers()[1], dtype=np.int64)[j.offset : j.offset + n + 1]
    data = j.buffers()[2]
    buf = np.frombuffer(data, dtype=np.uint8) if data is not None else np.zeros(0, dtype=np.uint8)
    return murmur3_128(buf, offsets)
