"""Keep the process's large memory blocks out of glibc's heaps while video is decoded.

glibc's ``malloc`` serves a block of at least its mmap threshold from a memory map of its
own, returned to the system on ``free``, and a smaller one from a heap (one per thread,
up to 8 per core), whose free space it keeps. The threshold starts at 128 KiB and rises to
the size of every mapped block freed, up to 32 MiB, so after the first 2.7K frame buffer
of a closed decoder, every later frame buffer, frame batch and encoder buffer lives in the
heaps of threads that come and go with each episode. Their free space is seldom where the
next episode's threads allocate, so peak memory grows with the episodes.

:func:`keep_large_blocks_mapped` fixes the threshold (which also stops it rising), so
blocks of 1 MiB and more are always mapped and go back on ``free``; the cost is a page
fault per 4 KiB the first time such a block is written (docs/performance.md, Export).
It changes the whole process for as long as it lives, which is why the exports call it
(the tool's processes spend their life decoding) and nothing else does.
"""

from __future__ import annotations

import ctypes
import functools
import sys

# glibc's malloc.h: the mallopt parameter of the mmap threshold
_M_MMAP_THRESHOLD = -3
LARGE_BLOCK_BYTES = 1 << 20


# once per process and threshold: the setting outlives the call, and calling mallopt
# again (two exports racing here included) would only set the same value
@functools.cache
def keep_large_blocks_mapped(threshold_bytes: int = LARGE_BLOCK_BYTES) -> bool:
    """Serve blocks of ``threshold_bytes`` and more from their own memory maps, for the rest
    of the process (glibc's ``mallopt(M_MMAP_THRESHOLD)``).

    Returns:
        True when the threshold is in force (set now or by an earlier call), False where
        the C library is not glibc (macOS, musl: their allocators return large blocks
        anyway) or refuses the value.
    """
    if not sys.platform.startswith("linux"):
        return False
    # the C library already loaded into this process (no search for its file)
    mallopt = getattr(ctypes.CDLL(None), "mallopt", None)
    if mallopt is None:  # not glibc
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    return bool(mallopt(_M_MMAP_THRESHOLD, threshold_bytes) == 1)
