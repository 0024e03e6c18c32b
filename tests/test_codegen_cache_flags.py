"""The compile cache of the generated controller is keyed on the compile flags.

A flags-only change must rebuild, not hit the cache. What is observed is independent of
the cache's own report: a stand-in compiler (``$CC``) that logs every invocation and writes
a placeholder output, so the test sees which compilations really ran and with which flags
(and needs no real compile: it is fast).
"""

from __future__ import annotations

import shutil
import stat

import pytest

from casroll import codegen

FAKE_CC = """#!/bin/sh
if [ "$1" = "--version" ]; then echo "fakecc 1.0"; exit 0; fi
echo "$*" >> "{log}"
out=""
prev=""
for a in "$@"; do
  if [ "$prev" = "-o" ]; then out="$a"; fi
  prev="$a"
done
echo "object" > "$out"
"""


@pytest.fixture
def sources(tmp_path, monkeypatch):
    """A copy of the committed sources and a logging stand-in compiler as $CC."""
    out = tmp_path / "paper_outI"
    shutil.copytree(codegen.default_model_dir(), out, ignore=shutil.ignore_patterns("build"))
    log = tmp_path / "cc.log"
    fake = tmp_path / "fakecc"
    fake.write_text(FAKE_CC.format(log=log))
    fake.chmod(fake.stat().st_mode | stat.S_IXUSR)
    monkeypatch.setenv("CC", str(fake))

    def calls() -> list[str]:
        return log.read_text().splitlines() if log.exists() else []

    return out, calls


def _compiles(lines: list[str]) -> list[str]:
    return [c for c in lines if " -c " in f" {c} "]


def test_a_flags_only_change_rebuilds_and_the_same_flags_hit_the_cache(sources):
    out, calls = sources
    n_groups = len(codegen.GROUPS)
    lib1, _ = codegen.compile_sources(out, flags="-O1")
    first = calls()
    assert len(_compiles(first)) == n_groups
    assert all("-O1" in c.split() for c in _compiles(first))
    # The same flags again: nothing is compiled.
    lib, hit = codegen.compile_sources(out, flags="-O1")
    assert calls() == first and hit and lib == lib1
    # Only the flags change: every group is compiled again, with the new flags.
    lib2, hit = codegen.compile_sources(out, flags="-O0")
    new = _compiles(calls()[len(first) :])
    assert not hit and lib2 != lib1 and lib2.is_file()
    assert len(new) == n_groups and all("-O0" in c.split() for c in new)
    # A change of one group's flags rebuilds too.
    before = len(calls())
    per_group = {g: "-O0" for g in codegen.GROUPS}
    per_group[codegen.GROUPS[0]] = "-O0 -fno-inline"
    _, hit = codegen.compile_sources(out, flags=per_group)
    new = _compiles(calls()[before:])
    assert not hit and new
    assert any("-fno-inline" in c.split() for c in new)
    # Back to the first flags: their library is still there (libraries are keyed by
    # content), so nothing is compiled and it is the one returned.
    before = len(calls())
    lib, hit = codegen.compile_sources(out, flags="-O1")
    assert calls()[before:] == [] and hit and lib == lib1
