"""Content checksum of our HDF5 files (leaf module: imports no stage).

The checksum covers what a file *means*, not how HDF5 laid it out on disk, so it survives
``h5repack`` (other chunking or compression) but catches any changed value:

- every dataset, visited in sorted path order: its path, dtype, shape and raw bytes
  (little-endian, C order);
- the attributes of the root and of every group and dataset, in sorted name order, except
  the checksum attribute itself (root attribute :data:`CHECKSUM_ATTR`).

The writers (``write_wind_file``, ``PlumeWriter.finish``) store it as the root attribute
``content_sha256``; ``plumebench validate`` recomputes and compares it.
"""

from __future__ import annotations

import hashlib

import numpy as np

CHECKSUM_ATTR = "content_sha256"

# Datasets are hashed in slabs so huge filament tables never sit in memory at once.
_SLAB_BYTES = 64 << 20


def _canonical(value) -> bytes:
    """Bytes of an attribute value, independent of how h5py happened to return it."""
    if isinstance(value, bytes):
        return b"b:" + value
    if isinstance(value, str):
        return b"s:" + value.encode("utf-8")
    arr = np.asarray(value)
    if arr.dtype.kind == "O":
        return b"o:" + repr([_canonical(v) for v in arr.ravel()]).encode()
    if arr.dtype.kind in "iub":
        arr = arr.astype("<i8")
    elif arr.dtype.kind == "f":
        arr = arr.astype("<f8")
    else:
        arr = arr.astype(arr.dtype.newbyteorder("<"))
    return f"{arr.dtype.str}{arr.shape}:".encode() + np.ascontiguousarray(arr).tobytes()


def _hash_attrs(digest, path: str, attrs, skip: str | None) -> None:
    for name in sorted(attrs.keys()):
        if name == skip:
            continue
        digest.update(f"attr {path}@{name}=".encode())
        digest.update(_canonical(attrs[name]))


def _hash_dataset(digest, path: str, dset) -> None:
    dtype = dset.dtype
    little = dtype.newbyteorder("<") if dtype.byteorder not in ("|", "=") else dtype
    digest.update(f"data {path} {little.str if not dtype.fields else dtype.descr} {dset.shape}:".encode())
    if dset.shape is None or dset.size == 0:
        return
    if dset.ndim == 0:
        digest.update(np.ascontiguousarray(dset[()]).tobytes())
        return
    row_bytes = max(1, dset.size // max(dset.shape[0], 1)) * dtype.itemsize
    step = max(1, _SLAB_BYTES // row_bytes)
    for lo in range(0, dset.shape[0], step):
        block = np.ascontiguousarray(dset[lo:lo + step])
        if not dtype.fields and block.dtype.byteorder == ">":
            block = block.astype(little)
        digest.update(block.tobytes())


def content_checksum(h5file) -> str:
    """Hex SHA-256 of an open HDF5 file's content (datasets and attributes).

    Parameters
    ----------
    h5file : h5py.File or h5py.Group
        An open file (read or write mode).  The root attribute ``content_sha256`` is
        excluded, so the value can be stored in the file it describes.

    Returns
    -------
    str
        64 hex digits.
    """
    import h5py

    digest = hashlib.sha256()
    _hash_attrs(digest, "/", h5file.attrs, CHECKSUM_ATTR)
    items: list[tuple[str, object]] = []
    h5file.visititems(lambda name, obj: items.append((name, obj)))
    for name, obj in sorted(items, key=lambda item: item[0]):
        _hash_attrs(digest, name, obj.attrs, None)
        if isinstance(obj, h5py.Dataset):
            _hash_dataset(digest, name, obj)
    return digest.hexdigest()


def stamp_checksum(h5file) -> str:
    """Compute :func:`content_checksum` and store it as root attribute ``content_sha256``."""
    value = content_checksum(h5file)
    h5file.attrs[CHECKSUM_ATTR] = value
    return value
