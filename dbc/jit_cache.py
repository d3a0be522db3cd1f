"""Stale compiled kernels: numba's on-disk cache (``cache=True``) is keyed by the stamp of
the file that defines a function. A kernel that calls jitted functions of *other* files
(``service/fdi/kernels.py`` inlines the reconstructions, regressors and drift checks) keeps
their old machine code when only those files change, and silently computes what the old
code did. Each package that caches kernels therefore calls :func:`invalidate_stale_kernels`
from its ``__init__``: one digest of all its sources; when it differs from the digest
stored beside the caches, the package's cached kernels are deleted and numba compiles
(and caches) them afresh.
"""

import hashlib
import os
from pathlib import Path

STAMP = "ehfdi-sources.sha256"


def _cache_dir(source: Path) -> Path:
    """Where numba caches the kernels of ``source``: under NUMBA_CACHE_DIR when it is set
    (numba's user-provided locator), else in the file's ``__pycache__``."""
    root = os.environ.get("NUMBA_CACHE_DIR")
    if root:
        from numba.core.caching import UserProvidedCacheLocator

        sub: str = UserProvidedCacheLocator.get_suitable_cache_subpath(str(source))  # type: ignore[no-untyped-call]
        return Path(root) / sub
    return source.parent / "__pycache__"


def sources_digest(package_dir: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(package_dir.rglob("*.py")):
        h.update(p.relative_to(package_dir).as_posix().encode())
        h.update(b"\0")
        h.update(p.read_bytes())
    return h.hexdigest()


def invalidate_stale_kernels(package_dir: Path) -> bool:
    """Delete the package's cached kernels if its sources changed since they were cached;
    True if it did. Never raises for an unwritable cache (numba then compiles in memory)."""
    digest = sources_digest(package_dir)
    stamp = _cache_dir(package_dir / "__init__.py") / STAMP
    try:
        if stamp.read_text() == digest:
            return False
    except OSError:
        pass
    for d in {_cache_dir(p) for p in package_dir.rglob("*.py")}:
        for f in d.glob("*.nb[ic]"):
            f.unlink(missing_ok=True)
    try:
        stamp.parent.mkdir(parents=True, exist_ok=True)
        stamp.write_text(digest)
    except OSError:
        pass
    return True
