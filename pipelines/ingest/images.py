"""Image payload helpers: sizes from JPEG/PNG headers (no decode), raw images encoded once."""

from __future__ import annotations

import struct

import cv2
import numpy as np

__all__ = ["compressed_info", "encode_raw", "RAW_ENCODINGS"]

_SOF = frozenset({0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF})


def _jpeg_size(b: bytes | memoryview) -> tuple[int, int] | None:
    """(width, height) from the first SOF marker, walking segments (bounded by ``len(b)``)."""
    i, n = 2, len(b)
    while i + 4 <= n:
        if b[i] != 0xFF:
            return None
        marker = b[i + 1]
        if marker == 0xFF:
            i += 1
            continue
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            i += 2
            continue
        (seg,) = struct.unpack_from(">H", b, i + 2)
        if marker in _SOF:
            if i + 9 > n:
                return None
            h, w = struct.unpack_from(">HH", b, i + 5)
            return (w, h) if w and h else None
        if seg < 2:
            return None
        i += 2 + seg
    return None


def compressed_info(data: bytes | memoryview) -> tuple[str, int, int] | None:
    """(encoding 'jpeg'|'png', width, height) of compressed image bytes, or None if neither."""
    if data[:3] == b"\xff\xd8\xff":
        size = _jpeg_size(data)
        if size is None:
            img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
            if img is None:
                return None
            size = (img.shape[1], img.shape[0])
        return ("jpeg", size[0], size[1])
    if data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) >= 24 and data[12:16] == b"IHDR":
        w, h = struct.unpack_from(">II", data, 16)
        return ("png", w, h)
    return None


#: sensor_msgs/Image encodings -> (dtype, channels, conversion to OpenCV's BGR order or None)
RAW_ENCODINGS: dict[str, tuple[type, int, int | None]] = {
    "mono8": (np.uint8, 1, None),
    "8uc1": (np.uint8, 1, None),
    "mono16": (np.uint16, 1, None),
    "16uc1": (np.uint16, 1, None),
    "bgr8": (np.uint8, 3, None),
    "8uc3": (np.uint8, 3, None),
    "rgb8": (np.uint8, 3, cv2.COLOR_RGB2BGR),
    "bgra8": (np.uint8, 4, None),
    "rgba8": (np.uint8, 4, cv2.COLOR_RGBA2BGRA),
    "bayer_rggb8": (np.uint8, 1, cv2.COLOR_BayerRG2BGR),
    "bayer_bggr8": (np.uint8, 1, cv2.COLOR_BayerBG2BGR),
    "bayer_gbrg8": (np.uint8, 1, cv2.COLOR_BayerGB2BGR),
    "bayer_grbg8": (np.uint8, 1, cv2.COLOR_BayerGR2BGR),
}


def encode_raw(
    data: np.ndarray | bytes,
    width: int,
    height: int,
    step: int,
    encoding: str,
    big_endian: bool,
    fmt: str,
    quality: int,
) -> bytes:
    """Encode a raw sensor_msgs/Image payload to PNG or JPEG (``fmt``); ValueError if it can't."""
    enc = encoding.lower()
    if enc not in RAW_ENCODINGS:
        raise ValueError(f"raw image encoding {encoding!r} is not supported")
    dtype, ch, conv = RAW_ENCODINGS[enc]
    isz = np.dtype(dtype).itemsize
    if width <= 0 or height <= 0 or step < width * ch * isz:
        raise ValueError(f"bad image geometry {width}x{height} step {step}")
    buf = np.frombuffer(data, np.uint8) if isinstance(data, bytes) else np.asarray(data, np.uint8)
    if buf.size < step * height:
        raise ValueError(f"image data of {buf.size} bytes < step*height = {step * height}")
    rows = buf[: step * height].reshape(height, step)[:, : width * ch * isz]
    img: np.ndarray = np.ascontiguousarray(rows).view(dtype)
    if isz > 1 and big_endian:
        img = img.byteswap()
    img = img.reshape(height, width, ch) if ch > 1 else img.reshape(height, width)
    if conv is not None:
        img = cv2.cvtColor(img, conv)
    if fmt == "jpeg":
        if img.dtype != np.uint8:
            img = (img.astype(np.uint16) >> 8).astype(np.uint8)
        ok, out = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, quality])
    else:
        ok, out = cv2.imencode(".png", img)
    if not ok:
        raise ValueError("OpenCV failed to encode the image")
    return bytes(out)
