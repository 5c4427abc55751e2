"""tools.cli.ptylink: bytes written to one end come out of the other, both ways, unchanged."""

from __future__ import annotations

import os
import select

from hypothesis import given, settings
from hypothesis import strategies as st

from tests.budget import examples
from tools.cli.ptylink import PtyLink


def _read(fd: int, n: int, timeout: float = 2.0) -> bytes:
    out = b""
    while len(out) < n:
        ready, _, _ = select.select([fd], [], [], timeout)
        if not ready:
            break
        out += os.read(fd, n - len(out))
    return out


@settings(max_examples=examples(10))
@given(st.binary(min_size=1, max_size=300), st.binary(min_size=1, max_size=300))
def test_bytes_cross_both_ways_unchanged(ab: bytes, ba: bytes) -> None:
    # Raw mode matters: COBS frames end in 0x00 and carry 0x0a, 0x0d, 0x03, 0x1a...
    with PtyLink() as link:
        a = os.open(link.names[0], os.O_RDWR | os.O_NOCTTY)
        b = os.open(link.names[1], os.O_RDWR | os.O_NOCTTY)
        try:
            os.write(a, ab)
            assert _read(b, len(ab)) == ab
            os.write(b, ba)
            assert _read(a, len(ba)) == ba
        finally:
            os.close(a)
            os.close(b)
