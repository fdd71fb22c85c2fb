"""Reading a file a user names, with a byte cap: ``/dev/zero``, a FIFO or a huge file given where
a calibration, a config or a sidecar is expected is refused once the cap is passed, before it
fills the memory."""

from __future__ import annotations

__all__ = ["SMALL_FILE_BYTES", "read_capped"]

#: The cap of a small structured file (a calibration, a run config, a sidecar, a register map): 16 MiB.
SMALL_FILE_BYTES = 16 << 20


def read_capped(path, *, limit: int = SMALL_FILE_BYTES, what: str = "file", error: type[Exception] = ValueError) -> bytes:
    """The bytes of ``path``, at most ``limit``; ``error`` (naming the path, ``what`` it should be
    and the cap) for a longer one. ``OSError`` as ``open`` raises it.

    Examples
    --------
    >>> with open("cal.json", "w") as f:
    ...     _ = f.write("{}")
    >>> read_capped("cal.json", what="calibration")
    b'{}'
    >>> read_capped("/dev/zero", limit=1 << 20, what="calibration")
    Traceback (most recent call last):
    ...
    ValueError: /dev/zero: more than 1 MiB: not a calibration (is it the file you meant?)
    """
    with open(path, "rb") as f:
        data = f.read(limit + 1)
    if len(data) > limit:
        size = f"{limit >> 20} MiB" if limit >= 1 << 20 else f"{limit} bytes"
        raise error(f"{path}: more than {size}: not a {what} (is it the file you meant?)")
    return data
