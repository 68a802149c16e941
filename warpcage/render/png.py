"""A minimal PNG writer (zlib and struct only): 8-bit RGB or RGBA, written atomically."""

from __future__ import annotations

import os
import struct
import zlib

import numpy as np

from ..mesh import atomic_write

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_COLOR_TYPES = {3: 2, 4: 6}  # channels -> PNG colour type (truecolour, truecolour with alpha)


def png_bytes(image: np.ndarray) -> bytes:
    """Encode a picture as PNG.

    Parameters
    ----------
    image : (h, w, 3) or (h, w, 4) array
        RGB or RGBA; floats in 0..1 (as from :func:`warpcage.render.render`) or uint8.

    Returns
    -------
    bytes
        The PNG file: one IDAT chunk, every row unfiltered, deflated.
    """
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] not in _COLOR_TYPES or 0 in image.shape:
        raise ValueError(f"expected an (h, w, 3) or (h, w, 4) picture, got shape {image.shape}")
    if image.dtype != np.uint8:
        image = np.round(np.clip(image, 0.0, 1.0) * 255.0).astype(np.uint8)
    height, width, channels = image.shape
    rows = np.zeros((height, 1 + width * channels), dtype=np.uint8)  # first byte of a row: filter 0
    rows[:, 1:] = image.reshape(height, width * channels)
    header = struct.pack(">IIBBBBB", width, height, 8, _COLOR_TYPES[channels], 0, 0, 0)
    return (PNG_SIGNATURE + _chunk(b"IHDR", header) + _chunk(b"IDAT", zlib.compress(rows.tobytes(), 6))
            + _chunk(b"IEND", b""))


def write_png(path: str | os.PathLike, image: np.ndarray) -> None:
    """Write ``image`` (see :func:`png_bytes`) at ``path`` atomically: all of it, or nothing."""
    atomic_write(path, lambda: png_bytes(image))


def _chunk(kind: bytes, data: bytes) -> bytes:
    """One PNG chunk: length, type, data, CRC-32 of type and data."""
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
