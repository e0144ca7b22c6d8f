"""The one way this package compiles its loops with numba.

numba caches a compiled function beside its source (``__pycache__/*.nbi``, ``*.nbc``) and
trusts the cache while that one source file is unchanged. The functions here call compiled
functions of other modules and read their constants at compile time (team_engine reads
engine's row layout), so an edit to one module can leave another's cache stale: the old code,
run without a word. :func:`invalidate_stale_caches` guards against it: the package's caches
are kept for one digest of every source the compiled code is built from (COMPILED_SOURCES),
and dropped, all of them, when that digest changes (an edit in a checkout, a pull). An
installed package that cannot write beside its sources keeps numba's own rule (a reinstall
rewrites every file, which numba sees).
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any, Callable, cast, Iterable, TypeVar

import numba

F = TypeVar('F', bound=Callable[..., Any])

#: The package's directory.
PACKAGE = Path(__file__).resolve().parent.parent
#: What the compiled code is built from, relative to the package: whole directories (their
#: ``*.py``) and single modules.
COMPILED_SOURCES = ('core', 'filters', 'estimator', 'dataio/cdr.py', 'dataio/mcap.py',
                    'bench/steps.py')
#: Where the digest of the sources the caches were compiled from is kept.
DIGEST_FILE = '__pycache__/numba-sources.sha256'


def source_files(root: Path, sources: Iterable[str]) -> list[Path]:
    """Return the files of sources (directories' ``*.py``, or files) under root, sorted."""
    out: list[Path] = []
    for name in sources:
        path = root / name
        out += sorted(path.glob('*.py')) if path.is_dir() else [path]
    return sorted(set(out))


def sources_digest(root: Path, files: Iterable[Path]) -> str:
    """Return the SHA-256 of the files' paths (relative to root) and contents."""
    h = hashlib.sha256()
    for f in files:
        h.update(str(f.relative_to(root)).encode() + b'\0')
        h.update(f.read_bytes() if f.exists() else b'')
        h.update(b'\0')
    return h.hexdigest()


def invalidate_stale_caches(root: Path = PACKAGE,
                            sources: Iterable[str] = COMPILED_SOURCES) -> int:
    """Drop numba's caches under root when the compiled sources changed since they were made.

    Returns:
        How many cache files were removed (0 when the digest matches, or nothing can be
        written there).
    """
    digest = sources_digest(root, source_files(root, sources))
    stamp = root / DIGEST_FILE
    try:
        if stamp.read_text() == digest:
            return 0
    except OSError:
        pass
    removed = 0
    try:
        for pattern in ('**/__pycache__/*.nbi', '**/__pycache__/*.nbc'):
            for f in root.glob(pattern):
                f.unlink(missing_ok=True)
                removed += 1
        stamp.parent.mkdir(exist_ok=True)
        tmp = stamp.with_name(f'{stamp.name}.{os.getpid()}')
        tmp.write_text(digest)
        tmp.replace(stamp)
    except OSError:
        return removed
    return removed


invalidate_stale_caches()


def jit(f: F) -> F:
    """Compile f with numba (nopython, cached on disk, without the GIL)."""
    return cast(F, numba.njit(cache=True, nogil=True)(f))
