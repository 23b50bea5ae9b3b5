"""keep_large_blocks_mapped: after it, a freed large block does not pull the next ones into
glibc's heaps (each case in a fresh process: the setting lasts for the process's life, and
this one may have run an export already)."""

from __future__ import annotations

import ctypes
import json
import platform
import subprocess
import sys

import pytest

from maniwav_data.media.allocator import keep_large_blocks_mapped

# allocate, free and allocate again an 8 MB block (a 2.7K frame buffer's size), then report
# how much of the second one glibc serves from a memory map of its own (mallinfo2's hblkhd)
_PROBE = """
import ctypes, json, sys
import numpy as np
from maniwav_data.media.allocator import keep_large_blocks_mapped
applied = keep_large_blocks_mapped() if sys.argv[1] == "1" else None
class Info(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in ("arena", "ordblks", "smblks", "hblks",
                "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost")]
libc = ctypes.CDLL("libc.so.6")
libc.mallinfo2.restype = Info
first = np.ones(8 << 20, np.uint8)
del first
before = libc.mallinfo2().hblkhd
second = np.ones(8 << 20, np.uint8)
print(json.dumps({"applied": applied, "mapped": libc.mallinfo2().hblkhd - before}))
"""


GLIBC = sys.platform.startswith("linux") and platform.libc_ver()[0] == "glibc"


def _glibc_with_mallinfo2() -> bool:
    if not GLIBC:
        return False
    try:
        return hasattr(ctypes.CDLL("libc.so.6"), "mallinfo2")
    except OSError:
        return False


def _probe(apply: bool) -> dict[str, object]:
    out = subprocess.run(
        [sys.executable, "-c", _PROBE, "1" if apply else "0"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


@pytest.mark.skipif(not _glibc_with_mallinfo2(), reason="needs glibc 2.33+ (mallinfo2)")
def test_large_blocks_stay_mapped_after_a_free() -> None:
    # glibc's own behaviour, the reason for the setting: freeing a mapped 8 MB block raises
    # the threshold, and the next 8 MB block comes from a heap
    assert _probe(apply=False)["mapped"] == 0
    fixed = _probe(apply=True)
    assert fixed["applied"] is True
    assert fixed["mapped"] >= 8 << 20


@pytest.mark.skipif(not GLIBC, reason="glibc only")
def test_repeat_calls_report_the_setting_in_force() -> None:
    assert keep_large_blocks_mapped() is True
    assert keep_large_blocks_mapped() is True
