"""numba's on-disk cache of the twin's kernels, kept honest about the helpers
they inline.

numba keys a kernel's cache entry on its own source file only. The helpers the
kernels inline (`twin/compiled.py`'s numpy float semantics, `twin/sincos.py`'s
sines) are compiled into every caller's cached machine code, so an edit to a
helper alone would leave the truth's and the sensors' kernels running the old
helper until their own files changed. `drop_stale()` runs when the package is
first imported (before any kernel is called): it hashes the helpers' sources
and, when the hash differs from the one stamped beside the cache, removes every
cached kernel of the package, so the next call compiles afresh
(`python -m twin.warm` does it at install). Where the package's __pycache__
cannot be written, numba keeps no cache there and there is nothing to drop.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

HERE = Path(__file__).resolve().parent
#: the modules whose njit helpers are inlined into kernels of other modules
HELPERS = ("compiled.py", "sincos.py")
CACHE = HERE / "__pycache__"
STAMP = CACHE / "kernel-helpers.sha256"


def helpers_digest() -> str:
    """sha256 of the helpers' sources, in HELPERS order."""
    h = hashlib.sha256()
    for name in HELPERS:
        h.update((HERE / name).read_bytes())
    return h.hexdigest()


def drop_stale() -> bool:
    """Remove the cached kernels if the helpers changed since they were compiled;
    True if it removed them."""
    digest = helpers_digest()
    try:
        if STAMP.read_text(encoding="ascii").strip() == digest:
            return False
    except OSError:
        pass  # no stamp yet: the cache, if any, predates it
    try:
        for f in [*CACHE.glob("*.nbi"), *CACHE.glob("*.nbc")]:
            f.unlink(missing_ok=True)
        CACHE.mkdir(exist_ok=True)  # (no __pycache__ yet where bytecode is not written)
        STAMP.write_text(digest + "\n", encoding="ascii")
    except OSError:
        return False  # a read-only install: numba caches elsewhere or not at all
    return True
