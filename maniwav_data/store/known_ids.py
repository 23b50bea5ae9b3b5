"""What an error about an unknown id says: the valid ids, or the nearest ones, so that
``calibrate-latency ws -r taps`` or ``export -e 7`` tells the user which ids there are.
"""

from __future__ import annotations

import difflib
from collections.abc import Sequence

MAX_LISTED = 8


def valid_ids_hint(wanted: str, valid: Sequence[str]) -> str:
    """``"; did you mean 'gopro-hero7'?"``, else ``"; valid: a, b, c"`` (the first
    :data:`MAX_LISTED`, then how many more), else ``"; there are none"``."""
    if not valid:
        return "; there are none"
    near = difflib.get_close_matches(wanted, list(valid), n=3, cutoff=0.5)
    if not near:  # a short word inside a long id (`taps` in `src-taps`)
        near = [v for v in valid if wanted and wanted.lower() in v.lower()][:3]
    if near:
        return f"; did you mean {' or '.join(repr(n) for n in near)}?"
    shown = ", ".join(valid[:MAX_LISTED])
    more = len(valid) - MAX_LISTED
    return f"; valid: {shown}" + (f" and {more} more (maniwav info lists them)" if more > 0 else "")
