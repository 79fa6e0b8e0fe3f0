"""Image files whose format is the one their suffix names: PNG, JPEG or WebP.

A sheet is made as PNG bytes (:mod:`kaihara_kf.render.png`); :func:`write_image`
writes them as they are to a ``.png`` and re-encodes them with Pillow for
``.jpg``/``.jpeg`` and ``.webp``. Any other suffix, or none, is refused by
:func:`image_format` with a :class:`~kaihara_kf.errors.UsageError` naming the
suffixes written — callers check it before any work, so a wrong name costs nothing.
"""

from __future__ import annotations

import io
from os import PathLike
from pathlib import Path

from ..errors import UsageError
from ..io.fsutil import atomic_write_bytes

__all__ = ["IMAGE_SUFFIXES", "image_format", "image_suffixes_text", "encode_image", "write_image"]

#: Suffix (lower case) → Pillow format name, for every image suffix written.
IMAGE_SUFFIXES: dict[str, str] = {".png": "PNG", ".jpg": "JPEG", ".jpeg": "JPEG", ".webp": "WEBP"}
#: JPEG at 4:4:4 (no chroma subsampling): a sheet is thin coloured limbs and small text,
#: which 4:2:0 smears.
JPEG_QUALITY = 90
WEBP_QUALITY = 90


def image_suffixes_text() -> str:
    """``.png, .jpg, .jpeg or .webp``."""
    names = list(IMAGE_SUFFIXES)
    return ", ".join(names[:-1]) + " or " + names[-1]


def image_format(path: str | PathLike[str], *, option: str | None = None) -> str:
    """The Pillow format ``path``'s suffix names (``PNG``, ``JPEG``, ``WEBP``); refuses any other.

    ``option``: the option that names this path, for the message's hint (see
    :func:`kaihara_kf.options.describe`).
    """
    suffix = Path(path).suffix.lower()
    fmt = IMAGE_SUFFIXES.get(suffix)
    if fmt is None:
        said = f"'{Path(path).suffix}' is not an image format written here" if suffix else "no suffix"
        raise UsageError(f"{path}: {said}; name the image {image_suffixes_text()} "
                         f"(the format follows the suffix)", option=option)
    return fmt


def encode_image(png: bytes, fmt: str) -> bytes:
    """PNG bytes as ``fmt`` (a value of :data:`IMAGE_SUFFIXES`); PNG comes back unchanged."""
    if fmt == "PNG":
        return png
    from PIL import Image  # only for the formats that need it

    buf = io.BytesIO()
    with Image.open(io.BytesIO(png)) as src:
        rgb = src.convert("RGB")
    if fmt == "JPEG":
        rgb.save(buf, format="JPEG", quality=JPEG_QUALITY, subsampling=0, optimize=True)
    elif fmt == "WEBP":
        rgb.save(buf, format="WEBP", quality=WEBP_QUALITY, method=4)
    else:
        raise ValueError(f"not an image format written here: {fmt!r}")
    return buf.getvalue()


def write_image(path: str | PathLike[str], png: bytes) -> Path:
    """Write ``png`` to ``path`` atomically, in the format its suffix names (:func:`image_format`)."""
    return atomic_write_bytes(path, encode_image(png, image_format(path)))
