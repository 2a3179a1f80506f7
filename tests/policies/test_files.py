"""``replace_atomically``: the new file whole, or the old one untouched and no temporary left."""

import pytest

from policies.files import replace_atomically


def test_the_new_content_replaces_the_old(tmp_path):
    p = tmp_path / "a.json"
    p.write_text("old")
    replace_atomically(p, lambda tmp: tmp.write_text("new"))
    assert p.read_text() == "new" and [f.name for f in tmp_path.iterdir()] == ["a.json"]


def test_a_failing_writer_leaves_the_old_file_and_no_temporary(tmp_path):
    p = tmp_path / "a.json"
    p.write_text("old")

    def half(tmp):
        tmp.write_text("ne")
        raise OSError("disk full")

    with pytest.raises(OSError):
        replace_atomically(p, half)
    assert p.read_text() == "old" and [f.name for f in tmp_path.iterdir()] == ["a.json"]
