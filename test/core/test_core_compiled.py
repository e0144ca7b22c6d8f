"""numba's caches are dropped when a source the compiled code is built from changes."""
from __future__ import annotations

from pathlib import Path

from relloc_ros.core import compiled


def _tree(root: Path) -> list[Path]:
    """Write a small package: two compiled modules, one not compiled, cache files of each."""
    (root / 'core').mkdir(parents=True)
    (root / 'ros').mkdir()
    (root / 'core' / 'a.py').write_text('A = 1\n')
    (root / 'b.py').write_text('B = 2\n')
    (root / 'ros' / 'node.py').write_text('N = 3\n')
    return _caches(root)


def _caches(root: Path) -> list[Path]:
    files = [root / 'core' / '__pycache__' / 'a.f-1.py311.nbi',
             root / 'core' / '__pycache__' / 'a.f-1.py311.1.nbc',
             root / 'ros' / '__pycache__' / 'node.g-2.py311.nbi']
    for f in files:
        f.parent.mkdir(exist_ok=True)
        f.write_bytes(b'cache')
    return files


def test_caches_go_when_a_compiled_source_changes(tmp_path: Path) -> None:
    sources = ('core', 'b.py')
    files = _tree(tmp_path)
    # no digest yet: whatever is cached may be stale
    assert compiled.invalidate_stale_caches(tmp_path, sources) == 3
    assert not any(f.exists() for f in files)
    digest = (tmp_path / compiled.DIGEST_FILE).read_text()
    assert len(digest) == 64
    # unchanged sources: the caches stay
    files = _caches(tmp_path)
    assert compiled.invalidate_stale_caches(tmp_path, sources) == 0
    assert all(f.exists() for f in files)
    # a module outside the compiled sources: they stay
    (tmp_path / 'ros' / 'node.py').write_text('N = 4\n')
    assert compiled.invalidate_stale_caches(tmp_path, sources) == 0
    # one compiled module edited (a constant another one reads): every cache goes
    (tmp_path / 'b.py').write_text('B = 3\n')
    assert compiled.invalidate_stale_caches(tmp_path, sources) == 3
    assert not any(f.exists() for f in files)
    assert (tmp_path / compiled.DIGEST_FILE).read_text() != digest
    # a new module in a compiled directory changes the digest too
    _caches(tmp_path)
    (tmp_path / 'core' / 'c.py').write_text('C = 1\n')
    assert compiled.invalidate_stale_caches(tmp_path, sources) == 3


def test_the_package_digest_covers_the_compiled_modules() -> None:
    files = compiled.source_files(compiled.PACKAGE, compiled.COMPILED_SOURCES)
    names = {f.relative_to(compiled.PACKAGE).as_posix() for f in files}
    # every module that compiles with jit is among them
    users = {f.relative_to(compiled.PACKAGE).as_posix()
             for f in compiled.PACKAGE.rglob('*.py')
             if 'from relloc_ros.core.compiled import jit' in f.read_text()}
    assert users and users <= names
    assert 'estimator/engine.py' in names and 'estimator/team_engine.py' in names
    assert (compiled.PACKAGE / compiled.DIGEST_FILE).read_text() == \
        compiled.sources_digest(compiled.PACKAGE, files)
