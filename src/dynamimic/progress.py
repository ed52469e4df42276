"""Progress over a loop: a live bar on a terminal, one line at the end in a log.

tqdm's bar redraws itself with carriage returns; written to a file or a pipe, those become hundreds of
updates on one line. Where stderr is not a terminal the loop runs bare and one line says what it did.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator

from tqdm import tqdm


def progress(items: Iterable, desc: str, unit: str, shown: bool | None = None, leave: bool = True) -> Iterable:
    """`items`, with a tqdm bar on a terminal, or one summary line on stderr elsewhere; nothing at all
    where `shown` is False (None: shown on a terminal only, as tqdm does)."""
    if shown is False or (shown is None and not sys.stderr.isatty()):
        return items
    if sys.stderr.isatty():
        return tqdm(items, desc=desc, unit=unit, leave=leave)
    return _summarised(items, desc, unit)


def _summarised(items: Iterable, desc: str, unit: str) -> Iterator:
    start, count = time.perf_counter(), 0
    for item in items:
        yield item
        count += 1
    elapsed = time.perf_counter() - start
    print(f"{desc}: {count} {unit}s in {elapsed:.1f} s ({count / max(elapsed, 1e-9):.0f} {unit}/s)",
          file=sys.stderr, flush=True)
