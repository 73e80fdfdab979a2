"""Byte-reproducible ``.npz`` files.

``np.savez_compressed`` stamps every member with the current time, so two
identical runs would write different bytes. :func:`save_npz` writes the same
format (a zip of ``.npy`` members, read by ``np.load``) with a fixed
timestamp. Members are deflated except those named in ``stored``: raw
float32 point coordinates shrink by only ~11% under deflate yet cost ~90 ms
per HDL-64E scan to compress, while flow, instance and ground arrays shrink
to 1-2% in a few milliseconds (measured, docs/benchmarks.md).
"""

from __future__ import annotations

import io
import os
import zipfile
from collections.abc import Iterable

import numpy as np

FIXED_DATE = (1980, 1, 1, 0, 0, 0)


def save_npz(path: str | os.PathLike[str], arrays: dict[str, np.ndarray],
             stored: Iterable[str] = (), compresslevel: int = 1) -> None:
    """Write ``arrays`` to ``path`` as an ``.npz``; the same arrays give the same bytes.

    Args:
        path: output file.
        arrays: member name -> array, written in this order.
        stored: members written without compression.
        compresslevel: zlib level of the deflated members.
    """
    stored = set(stored)
    with zipfile.ZipFile(path, "w") as archive:
        for name, value in arrays.items():
            buffer = io.BytesIO()
            np.lib.format.write_array(buffer, np.asanyarray(value), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=FIXED_DATE)
            info.compress_type = zipfile.ZIP_STORED if name in stored else zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            archive.writestr(info, buffer.getvalue(), compresslevel=compresslevel)
