"""Tests of the commands' output helpers: nothing a user wrote is overwritten."""

from __future__ import annotations

import pytest

from formopt.commands._io import output_dir, output_path, record_outputs
from formopt.exceptions import FormoptError


def test_user_file_is_never_overwritten_without_force(tmp_path):
    user = tmp_path / "summary.json"
    user.write_text("mine")
    with pytest.raises(FormoptError, match="exists; pass --force"):
        output_dir(tmp_path, ["summary.json"], force=False)
    with pytest.raises(FormoptError, match="exists; pass --force"):
        output_path(user.with_suffix(".json"), (".json",), force=False)
    assert output_dir(tmp_path, ["summary.json"], force=True) == tmp_path


def test_own_unchanged_output_may_be_replaced(tmp_path):
    f = tmp_path / "fig.png"
    f.write_bytes(b"png")
    record_outputs([f])
    output_dir(tmp_path, ["fig.png"], force=False)
    output_path(f, (".png",), force=False)
    f.write_bytes(b"edited by the user")
    with pytest.raises(FormoptError, match="exists"):
        output_dir(tmp_path, ["fig.png"], force=False)


def test_output_path_checks(tmp_path):
    with pytest.raises(FormoptError, match="expected a file ending in .npz or .png"):
        output_path(tmp_path / "x.txt", (".npz", ".png"), force=False)
    with pytest.raises(FormoptError, match="does not exist"):
        output_path(tmp_path / "no" / "x.npz", (".npz",), force=False)
    (tmp_path / "d.npz").mkdir()
    with pytest.raises(FormoptError, match="is a directory"):
        output_path(tmp_path / "d.npz", (".npz",), force=True)


def test_output_dir_not_a_directory(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(FormoptError, match="not a directory"):
        output_dir(f, [], force=False)
