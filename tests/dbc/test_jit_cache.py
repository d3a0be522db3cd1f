"""Stale compiled kernels are deleted when any source of their package changes
(dbc/jit_cache.py): numba alone keys a cache by its defining file only."""

from pathlib import Path

import pytest

from dbc.jit_cache import invalidate_stale_kernels


@pytest.mark.parametrize("numba_cache_dir", [False, True])
def test_cached_kernels_are_deleted_when_a_source_changes(tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch,
                                                          numba_cache_dir: bool) -> None:
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    for f in ("__init__.py", "kernels.py", "sub/__init__.py", "sub/arsr.py"):
        (pkg / f).write_text(f"# {f}\n")
    if numba_cache_dir:
        monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "cache"))
    else:
        monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    assert invalidate_stale_kernels(pkg)  # no stamp yet
    from dbc.jit_cache import _cache_dir

    cached = _cache_dir(pkg / "kernels.py") / "kernels.front-1.py311.nbi"
    cached.parent.mkdir(parents=True, exist_ok=True)
    cached.write_bytes(b"index")
    assert not invalidate_stale_kernels(pkg) and cached.exists()  # nothing changed
    (pkg / "sub" / "arsr.py").write_text("# arsr changed\n")  # a callee in another file
    assert invalidate_stale_kernels(pkg) and not cached.exists()
    assert not invalidate_stale_kernels(pkg)
