"""twin.folders: a folder of named files, as the scenario lookup, the server's
scenario registry and the recordings store use it."""

from __future__ import annotations

import pytest

from twin.errors import UnknownName
from twin.folders import NamedFiles


def test_names_are_the_stems_of_safe_files(tmp_path):
    for name in ("b.toml", "a.toml", ".hidden.toml", "notes.txt", "x y.toml"):
        (tmp_path / name).write_text("")
    (tmp_path / "dir.toml").mkdir()
    files = NamedFiles(tmp_path, ".toml", "scenario")
    assert files.names() == ["a", "b"]
    assert files.path("a") == tmp_path / "a.toml" and files.find("c") is None
    assert files.new_path("c") == tmp_path / "c.toml"


@pytest.mark.parametrize("bad", ["../etc/passwd", "a/b", "", ".hidden", "dir", 3])
def test_an_unknown_or_unsafe_name_says_which_are_valid(tmp_path, bad):
    (tmp_path / "a.toml").write_text("")
    (tmp_path / "dir.toml").mkdir()
    with pytest.raises(UnknownName, match="unknown scenario .*valid: a$"):
        NamedFiles(tmp_path, ".toml", "scenario").path(bad)


def test_a_missing_folder_has_no_names_and_lists_the_last_ones(tmp_path):
    assert NamedFiles(tmp_path / "none", ".jsonl", "session").names() == []
    for i in range(30):
        (tmp_path / f"s{i:02d}.jsonl").write_text("")
    with pytest.raises(UnknownName) as err:
        NamedFiles(tmp_path, ".jsonl", "session", listed=3).path("zz")
    assert err.value.valid == ["s27", "s28", "s29"]
