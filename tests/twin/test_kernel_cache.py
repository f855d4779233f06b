"""twin.kernel_cache: cached kernels are dropped when a helper they inline
changes, and kept otherwise (a fake package folder, not the real cache)."""

from __future__ import annotations

import pytest

from twin import kernel_cache


@pytest.fixture
def package(tmp_path, monkeypatch):
    for name in kernel_cache.HELPERS:
        (tmp_path / name).write_text(f"# {name}\n")
    cache = tmp_path / "__pycache__"
    monkeypatch.setattr(kernel_cache, "HERE", tmp_path)
    monkeypatch.setattr(kernel_cache, "CACHE", cache)
    monkeypatch.setattr(kernel_cache, "STAMP", cache / "kernel-helpers.sha256")
    return tmp_path


def cached(package, *names):
    (package / "__pycache__").mkdir(exist_ok=True)
    for n in names:
        (package / "__pycache__" / n).write_bytes(b"x")


def left(package) -> list[str]:
    return sorted(p.name for p in (package / "__pycache__").iterdir() if p.suffix in (".nbi", ".nbc"))


def test_kernels_cached_before_any_stamp_are_dropped_once(package):
    cached(package, "truth._true_xy-1.py311.nbi", "truth._true_xy-1.py311.1.nbc")
    assert kernel_cache.drop_stale() is True
    assert left(package) == []
    cached(package, "truth._true_xy-1.py311.nbi")  # compiled afresh on the new helpers
    assert kernel_cache.drop_stale() is False
    assert left(package) == ["truth._true_xy-1.py311.nbi"]


def test_an_edited_helper_drops_every_cached_kernel(package):
    kernel_cache.drop_stale()
    cached(package, "truepath.path_at-9.py311.nbi", "motion._plan-3.py311.2.nbc")
    (package / "sincos.py").write_text("# sincos.py, edited\n")
    assert kernel_cache.drop_stale() is True
    assert left(package) == []


def test_a_missing_cache_folder_gets_its_stamp(package):
    assert not (package / "__pycache__").exists()
    assert kernel_cache.drop_stale() is True
    assert kernel_cache.drop_stale() is False
