"""Opening FITS files that may be hostile: sizes are checked from the headers before any data is
read, compressed files are decompressed as a bounded stream, and astropy's warnings are caught.

A FITS file is a sequence of HDUs, each a header of 2880-byte blocks of 80-character cards ending
with ``END``, then data of ``|BITPIX|/8 * GCOUNT * (PCOUNT + NAXIS1 * ... * NAXISn)`` bytes padded
to whole blocks. :func:`scan_fits` walks that structure itself, reading headers and data one HDU
at a time and refusing, with an error naming the HDU and keyword, a header that declares more
data than the file holds or than :data:`MAX_FITS_BYTES`, before allocating anything for it. A
gzip- or bzip2-compressed file is read through a decompressing stream, so an archive that would
expand to gigabytes is refused after at most :data:`MAX_FITS_BYTES` of output, never decompressed
to find out. Only the HDUs so checked are handed to astropy.
"""

from __future__ import annotations

import bz2
import gzip
import io
import math
import threading
import warnings
import zlib
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, cast

from astropy.io import fits

from tomoscope.atmosphere.formats.common import ProfileFormatError

BLOCK = 2880
MAX_FITS_BYTES = 256 * 2**20
"""Largest FITS content (decompressed) a profile file may have: 256 MiB."""
MAX_HEADER_BLOCKS = 1000
"""Largest header of one HDU, in 2880-byte blocks (36 000 cards)."""
MAX_HDUS = 1000
_BITPIX = (8, 16, 32, 64, -32, -64)
WARNINGS_LOCK = threading.RLock()
"""Held while astropy's warnings are caught: ``warnings.catch_warnings`` swaps process-wide
state, so two threads reading FITS files at once (uploads) take turns."""


@dataclass(frozen=True)
class HduInfo:
    """What a header declares, as checked by :func:`scan_fits`."""

    index: int
    bitpix: int
    shape: tuple[int, ...]
    """NAXISn in FITS order (NAXIS1 first); numpy's shape is the reverse."""
    data_bytes: int
    xtension: str


def _read_upto(stream: IO[bytes], n: int) -> bytes:
    """Up to ``n`` bytes (fewer only at the end of the stream)."""
    parts: list[bytes] = []
    got = 0
    while got < n:
        chunk = stream.read(min(n - got, 1 << 20))
        if not chunk:
            break
        parts.append(chunk)
        got += len(chunk)
    return b"".join(parts)


def _open_stream(path: Path) -> tuple[IO[bytes], str | None]:
    try:
        fh = open(path, "rb")
    except OSError as exc:
        raise ProfileFormatError(f"cannot be read ({exc.strerror})", path) from exc
    magic = fh.read(4)
    fh.seek(0)
    if magic[:2] == b"\x1f\x8b":
        return cast(IO[bytes], gzip.GzipFile(fileobj=fh, mode="rb")), "gzip"
    if magic[:3] == b"BZh":
        return cast(IO[bytes], bz2.BZ2File(fh, mode="rb")), "bzip2"
    if magic == b"PK\x03\x04":
        fh.close()
        raise ProfileFormatError("a zip archive: unzip it and read the FITS file inside", path)
    return fh, None


def _card_int(card: bytes, key: str, path: Path, hdu: int) -> int:
    text = card[10:].split(b"/")[0].strip().decode("ascii", errors="replace")
    try:
        return int(text)
    except ValueError:
        raise ProfileFormatError(f"value {text[:20]!r} is not an integer", path, hdu=hdu,
                                 keyword=key) from None


def _scan_header(stream: IO[bytes], first: bytes, path: Path, hdu: int
                 ) -> tuple[bytes, HduInfo]:
    blocks = [first]
    values: dict[str, int] = {}
    xtension = "PRIMARY" if hdu == 0 else ""
    ended = False
    n_blocks = 0
    while not ended:
        block = blocks[-1]
        n_blocks += 1
        for i in range(0, BLOCK, 80):
            card = block[i:i + 80]
            key = card[:8].decode("ascii", errors="replace").strip()
            if key == "END":
                ended = True
                break
            if card[8:10] != b"= ":
                continue
            if key == "XTENSION" and hdu > 0:
                xtension = card[10:].split(b"/")[0].strip().strip(b"'").strip().decode(
                    "ascii", errors="replace")
            elif (key in ("BITPIX", "NAXIS", "PCOUNT", "GCOUNT")
                  or (key.startswith("NAXIS") and key[5:].isdigit())) and key not in values:
                values[key] = _card_int(card, key, path, hdu)
        if ended:
            break
        if n_blocks >= MAX_HEADER_BLOCKS:
            raise ProfileFormatError(f"header longer than {MAX_HEADER_BLOCKS} blocks without "
                                     "an END card", path, hdu=hdu, keyword="END")
        nxt = _read_upto(stream, BLOCK)
        if len(nxt) < BLOCK:
            raise ProfileFormatError("header cut short (no END card)", path, hdu=hdu,
                                     keyword="END")
        blocks.append(nxt)
    bitpix = values.get("BITPIX")
    if bitpix not in _BITPIX:
        raise ProfileFormatError(f"BITPIX {bitpix} is not one of {_BITPIX}", path, hdu=hdu,
                                 keyword="BITPIX")
    naxis = values.get("NAXIS")
    if naxis is None or not 0 <= naxis <= 999:
        raise ProfileFormatError(f"NAXIS {naxis} is not in 0..999", path, hdu=hdu,
                                 keyword="NAXIS")
    shape = []
    for k in range(1, naxis + 1):
        v = values.get(f"NAXIS{k}")
        if v is None or v < 0:
            raise ProfileFormatError(f"NAXIS{k} {v} is not an integer >= 0", path, hdu=hdu,
                                     keyword=f"NAXIS{k}")
        shape.append(v)
    pcount = values.get("PCOUNT", 0)
    gcount = values.get("GCOUNT", 1)
    if pcount < 0 or gcount < 0:
        key = "PCOUNT" if pcount < 0 else "GCOUNT"
        raise ProfileFormatError(f"{key} is negative", path, hdu=hdu, keyword=key)
    elements = math.prod(shape) if naxis else 0
    if hdu > 0 and xtension == "BINTABLE":
        elements = elements + pcount  # the heap follows the table
    data_bytes = abs(bitpix) // 8 * gcount * elements if naxis or pcount else 0
    return b"".join(blocks), HduInfo(hdu, bitpix, tuple(shape), data_bytes, xtension)


def scan_fits(path: Path, max_bytes: int = MAX_FITS_BYTES) -> tuple[bytes, list[HduInfo],
                                                                      list[str]]:
    """The checked HDUs of a FITS file as bytes, what each declares, and notes for the report.

    Raises :class:`ProfileFormatError` (naming HDU and keyword) for a header that declares more
    data than ``max_bytes`` or than the file holds, a header without ``END``, or a file that is
    not FITS; decompressed content beyond ``max_bytes`` is never produced.
    """
    stream, compression = _open_stream(path)
    notes: list[str] = []
    if compression:
        notes.append(f"{compression}-compressed: decompressed while reading "
                     f"(at most {max_bytes} bytes)")
    out = bytearray()
    infos: list[HduInfo] = []
    try:
        with stream:
            while True:
                hdu = len(infos)
                first = _read_upto(stream, BLOCK)
                if not first:
                    break
                if hdu == 0 and not first.startswith(b"SIMPLE  ="):
                    raise ProfileFormatError("not a FITS file (it does not start with SIMPLE)",
                                             path, hdu=0, keyword="SIMPLE")
                if hdu > 0 and not first.startswith(b"XTENSION"):
                    notes.append(f"content after HDU {hdu - 1} is not an HDU (no XTENSION "
                                 "card): not read")
                    break
                if hdu >= MAX_HDUS:
                    raise ProfileFormatError(f"more than {MAX_HDUS} HDUs", path, hdu=hdu)
                if len(first) < BLOCK:
                    raise ProfileFormatError("header cut short (no END card)", path, hdu=hdu,
                                             keyword="END")
                header, info = _scan_header(stream, first, path, hdu)
                padded = -(-info.data_bytes // BLOCK) * BLOCK
                if len(out) + len(header) + padded > max_bytes:
                    key = _largest_axis(info)
                    raise ProfileFormatError(
                        f"declares {info.data_bytes} bytes of data ({_dims(info)}), more than "
                        f"the {max_bytes} bytes a profile file may hold", path, hdu=hdu,
                        keyword=key)
                data = _read_upto(stream, padded)
                if len(data) < info.data_bytes:
                    raise ProfileFormatError(
                        f"data cut short: the header declares {info.data_bytes} bytes "
                        f"({_dims(info)}), the file holds {len(data)}", path, hdu=hdu,
                        keyword=_largest_axis(info))
                out += header
                out += data
                out += b"\0" * (padded - len(data))
                infos.append(info)
    except (OSError, EOFError, zlib.error) as exc:
        raise ProfileFormatError(f"cannot be read ({compression or 'file'} error: {exc})",
                                 path) from exc
    if not infos:
        raise ProfileFormatError("empty file: not a FITS file", path)
    return bytes(out), infos, notes


def safe_header(header: fits.Header, ignored: list[str] | None = None) -> dict[str, Any]:
    """The header's cards as keyword -> value, the first of each keyword; cards astropy cannot
    parse are left out (and said in ``ignored``) instead of failing the read."""
    out: dict[str, Any] = {}
    bad: list[str] = []
    for card in header.cards:
        key = str(card.keyword)
        if not key or key in ("COMMENT", "HISTORY") or key in out:
            continue
        try:
            out[key] = card.value
        except Exception:  # astropy's VerifyError and its kin: the card is unusable
            bad.append(key)
    if bad and ignored is not None:
        ignored.append(f"header cards {', '.join(bad[:10])}: not parsable, not read")
    return out


def _largest_axis(info: HduInfo) -> str:
    if not info.shape:
        return "PCOUNT"
    k = max(range(len(info.shape)), key=lambda i: info.shape[i])
    return f"NAXIS{k + 1}"


def _dims(info: HduInfo) -> str:
    axes = " x ".join(f"NAXIS{k + 1} = {v}" for k, v in enumerate(info.shape))
    return f"{axes}, BITPIX = {info.bitpix}" if axes else f"BITPIX = {info.bitpix}"


@contextmanager
def open_fits(path: Path, notes: list[str] | None = None,
              max_bytes: int = MAX_FITS_BYTES) -> Iterator[tuple[fits.HDUList, list[HduInfo]]]:
    """The checked HDUs as an astropy HDUList (in memory), with their declared sizes.

    astropy's warnings while opening and while the block runs are caught and appended to
    ``notes`` instead of being printed.
    """
    data, infos, scan_notes = scan_fits(path, max_bytes)
    if notes is not None:
        notes.extend(scan_notes)
    with WARNINGS_LOCK, warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            hdul = fits.open(io.BytesIO(data), memmap=False, lazy_load_hdus=False)
        except (OSError, ValueError, TypeError, IndexError, KeyError) as exc:
            raise ProfileFormatError(f"not a readable FITS file ({exc})", path) from exc
        try:
            yield hdul, infos
        finally:
            hdul.close()
    if notes is not None:
        for w in caught:
            text = f"astropy warned: {str(w.message).strip()[:200]}"
            if text not in notes:
                notes.append(text)
