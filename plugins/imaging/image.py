"""Reading detector frames: 8- or 16-bit grey images, with the significant bit depth found from the data.

Many cameras store N-bit samples (10, 12, 14) in the upper bits of 16-bit words: every value is then a
multiple of 2**(16 - N), except saturated pixels, which some cameras write as 65535. The reader finds
that shift and returns the samples in native ADU (0 .. 2**N - 1).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from metrostand.errors import UserError


class ImageReadError(UserError, ValueError):
    """A frame file cannot be read as a grey detector image; the message names the file."""


@dataclass(frozen=True)
class Image:
    """One detector frame in native ADU.

    ``data`` float64 (rows = v, columns = u), ``bits`` the significant bit depth, ``saturation`` the ADU
    value at and above which a pixel is clipped, ``name`` the file name (or a label).
    """

    data: np.ndarray
    bits: int
    name: str
    path: Path | None = None

    @property
    def saturation(self) -> float:
        return float(2**self.bits - 1)

    @property
    def saturated(self) -> np.ndarray:
        return self.data >= self.saturation

    @property
    def shape(self) -> tuple[int, int]:
        return self.data.shape  # type: ignore[return-value]


def from_array(raw: np.ndarray, name: str = "array", path: Path | None = None) -> Image:
    """Wrap a 2-D uint8/uint16 (or float, taken as native ADU with 16 bits) array as an :class:`Image`."""
    raw = np.asarray(raw)
    if raw.ndim != 2:
        raise ImageReadError(f"{name}: expected a 2-D grey image, got shape {raw.shape}")
    if raw.dtype == np.uint8:
        return Image(raw.astype(np.float64), 8, name, path)
    if raw.dtype == np.uint16:
        shift = _unused_low_bits(raw)
        data = raw.astype(np.float64) / 2.0**shift  # a full-scale 65535 becomes 2**bits - 1 + fraction
        return Image(np.minimum(data, 2.0 ** (16 - shift) - 1), 16 - shift, name, path)
    if np.issubdtype(raw.dtype, np.floating) or np.issubdtype(raw.dtype, np.integer):
        data = raw.astype(np.float64)
        if not np.all(np.isfinite(data)):
            raise ImageReadError(f"{name}: image holds non-finite values")
        return Image(data, 16, name, path)
    raise ImageReadError(f"{name}: unsupported pixel type {raw.dtype}")


def _unused_low_bits(raw: np.ndarray, max_shift: int = 8) -> int:
    """Number of low bits that are zero in every non-saturated sample (0 .. max_shift)."""
    values = raw[raw != np.iinfo(np.uint16).max]
    if values.size == 0:
        return 0
    ored = int(np.bitwise_or.reduce(values.ravel()))
    if ored == 0:
        return 0
    shift = (ored & -ored).bit_length() - 1  # index of the lowest set bit
    return min(shift, max_shift)


def read_image(path: str | Path) -> Image:
    """Read a grey frame (TIFF through tifffile, PNG/PGM/other formats through OpenCV, ``.npy``).

    Raises :class:`ImageReadError` naming the file when it is missing, unreadable, not 2-D or of an
    unsupported pixel type.
    """
    path = Path(path)
    if not path.is_file():
        raise ImageReadError(f"{path}: no such file")
    suffix = path.suffix.lower()
    try:
        if suffix in (".tif", ".tiff"):
            import tifffile

            raw = tifffile.imread(path)
        elif suffix == ".npy":
            raw = np.load(path, allow_pickle=False)
        else:
            import cv2

            raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
            if raw is None:
                raise ImageReadError(f"{path}: OpenCV cannot decode this file")
    except ImageReadError:
        raise
    except Exception as exc:  # noqa: BLE001 - any decoder failure is reported with the file named
        raise ImageReadError(f"{path}: cannot read image ({type(exc).__name__}: {exc})") from exc
    return from_array(raw, path.name, path)
