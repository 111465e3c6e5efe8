"""Tests of the commands' output helpers: nothing a user wrote is overwritten, outputs are
crash-safe, one writer per folder, JSON is strict."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

from formopt.commands._io import (
    MANIFEST,
    atomic_output,
    json_safe,
    open_output_dir,
    output_dir,
    output_path,
    record_outputs,
    to_json,
)
from formopt.exceptions import FormoptError


def _stage(od, name: str, data: bytes) -> None:
    p = od.staging / name
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_bytes(data)


def test_user_file_is_never_overwritten_without_force(tmp_path):
    user = tmp_path / "summary.json"
    user.write_text("mine")
    with pytest.raises(FormoptError, match="exists; pass --force"):
        output_dir(tmp_path, ["summary.json"], force=False)
    with pytest.raises(FormoptError, match="exists; pass --force"):
        open_output_dir(tmp_path, ["summary.json"], force=False)
    with pytest.raises(FormoptError, match="exists; pass --force"):
        output_path(user.with_suffix(".json"), (".json",), force=False)
    assert output_dir(tmp_path, ["summary.json"], force=True) == tmp_path
    assert user.read_text() == "mine"


def test_own_unchanged_output_may_be_replaced_in_a_folder(tmp_path):
    od = open_output_dir(tmp_path, ["fig.png"], force=False)
    _stage(od, "fig.png", b"png 1")
    od.commit()
    od = open_output_dir(tmp_path, ["fig.png"], force=False)  # ours, unchanged: fine
    _stage(od, "fig.png", b"png 2")
    od.commit()
    assert (tmp_path / "fig.png").read_bytes() == b"png 2"
    (tmp_path / "fig.png").write_bytes(b"edited by the user")
    with pytest.raises(FormoptError, match="exists"):
        open_output_dir(tmp_path, ["fig.png"], force=False)


def test_a_single_out_file_needs_force_even_if_a_manifest_lists_it(tmp_path):
    # `flo --out DIR/run.png` must not replace a run's figure: single files need --force.
    f = tmp_path / "run.png"
    f.write_bytes(b"png")
    record_outputs([f])
    with pytest.raises(FormoptError, match="exists; pass --force"):
        output_path(f, (".png",), force=False)
    assert output_path(f, (".png",), force=True) == f


def test_output_path_checks(tmp_path):
    with pytest.raises(FormoptError, match="expected a file ending in .npz or .png"):
        output_path(tmp_path / "x.txt", (".npz", ".png"), force=False)
    with pytest.raises(FormoptError, match="does not exist"):
        output_path(tmp_path / "no" / "x.npz", (".npz",), force=False)
    (tmp_path / "d.npz").mkdir()
    with pytest.raises(FormoptError, match="is a directory"):
        output_path(tmp_path / "d.npz", (".npz",), force=True)
    with pytest.raises(FormoptError, match="expected a file name, got ''"):
        output_path("", (".npz",), force=False)
    with pytest.raises(FormoptError, match="expected a directory name, got ''"):
        open_output_dir("", [], force=False)


def test_upper_case_suffix_writes_exactly_that_name(tmp_path):
    # numpy appends ".npz" to any name not ending in ".npz": flo.NPZ became flo.NPZ.npz.
    out = output_path(tmp_path / "flo.NPZ", (".npz",), force=False)
    with atomic_output(out, force=False) as tmp:
        np.savez_compressed(tmp, a=np.arange(3))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["flo.NPZ"]
    with np.load(tmp_path / "flo.NPZ") as z:
        assert z["a"].tolist() == [0, 1, 2]
    with pytest.raises(FormoptError, match="exists"):
        output_path(tmp_path / "flo.NPZ", (".npz",), force=False)


def test_file_created_while_computing_is_not_replaced(tmp_path):
    out = output_path(tmp_path / "nf.npz", (".npz",), force=False)
    with pytest.raises(FormoptError, match="created while formopt was computing"):
        with atomic_output(out, force=False) as tmp:
            np.savez_compressed(tmp, a=np.arange(3))
            out.write_text("the user's file")  # appears during the computation
    assert out.read_text() == "the user's file"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["nf.npz"]  # no temporary left


def test_file_created_in_a_folder_while_computing_is_not_replaced(tmp_path):
    od = open_output_dir(tmp_path, ["summary.json"], force=False)
    _stage(od, "summary.json", b"{}")
    (tmp_path / "summary.json").write_text("mine")
    with pytest.raises(FormoptError, match="created while formopt was computing"):
        od.commit()
    assert (tmp_path / "summary.json").read_text() == "mine"
    assert not list(tmp_path.glob(".formopt-staging-*"))


def test_dangling_symlinks_are_never_written_through(tmp_path):
    outside = tmp_path / "outside.npz"
    link = tmp_path / "link.npz"
    link.symlink_to(outside)
    with pytest.raises(FormoptError, match="symbolic link; pass --force"):
        output_path(link, (".npz",), force=False)
    # With --force the link itself is replaced, its target is never created.
    with atomic_output(output_path(link, (".npz",), force=True), force=True) as tmp:
        tmp.write_bytes(b"data")
    assert not outside.exists() and not link.is_symlink() and link.read_bytes() == b"data"

    folder = tmp_path / "run"
    folder.mkdir()
    (folder / "summary.json").symlink_to(tmp_path / "elsewhere.json")
    with pytest.raises(FormoptError, match="symbolic link; pass --force"):
        open_output_dir(folder, ["summary.json"], force=False)
    dangling_dir = tmp_path / "gone"
    dangling_dir.symlink_to(tmp_path / "nowhere")
    with pytest.raises(FormoptError, match="dangling symbolic link"):
        open_output_dir(dangling_dir, [], force=True)
    assert not (tmp_path / "elsewhere.json").exists() and not (tmp_path / "nowhere").exists()


def test_a_user_file_named_like_the_manifest_is_kept(tmp_path):
    (tmp_path / MANIFEST).write_text("my notes")
    with pytest.raises(FormoptError, match="not formopt's manifest; pass --force"):
        open_output_dir(tmp_path, ["summary.json"], force=False)
    assert (tmp_path / MANIFEST).read_text() == "my notes"
    # The first manifest format (a bare name -> sha256 mapping) is still recognised.
    (tmp_path / MANIFEST).write_text(json.dumps({"a.png": "0" * 64}))
    open_output_dir(tmp_path, ["summary.json"], force=False).abort()


def test_output_dir_not_a_directory(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(FormoptError, match="not a directory"):
        output_dir(f, [], force=False)
    # `paper --out p` where p/inputs is a file: refused before computing, even with --force.
    (tmp_path / "p").mkdir()
    (tmp_path / "p" / "inputs").write_text("x")
    with pytest.raises(FormoptError, match="inputs exists and is not a directory"):
        open_output_dir(tmp_path / "p", ["inputs/paper.toml"], force=True)


def test_unwritable_folder_is_refused_before_computing(tmp_path):
    # /proc/self is a directory in which nobody (root included) may create files.
    with pytest.raises(FormoptError, match="cannot"):
        open_output_dir("/proc/self", ["summary.json"], force=True)
    with pytest.raises(FormoptError, match="cannot write"):
        output_path("/proc/self/flo.npz", (".npz",), force=True)


def test_staged_outputs_appear_only_at_commit_manifest_last(tmp_path):
    od = open_output_dir(tmp_path, ["a/x.npz", "b.png"], force=False)
    _stage(od, "a/x.npz", b"x")
    _stage(od, "b.png", b"b")
    assert sorted(p.name for p in tmp_path.iterdir()) == [od.staging.name]  # not yet
    written = od.commit()
    assert sorted(str(p.relative_to(tmp_path)) for p in written) == ["a/x.npz", "b.png"]
    m = json.loads((tmp_path / MANIFEST).read_text())
    assert m["complete"] is True and set(m["files"]) == {"b.png"}
    assert set(json.loads((tmp_path / "a" / MANIFEST).read_text())["files"]) == {"x.npz"}
    assert not list(tmp_path.glob(".formopt-staging-*"))


def test_abort_leaves_the_old_result_and_a_stale_staging_folder_is_removed(tmp_path):
    od = open_output_dir(tmp_path, ["s.json"], force=False)
    _stage(od, "s.json", b"old")
    od.commit()
    od = open_output_dir(tmp_path, ["s.json"], force=False)
    _stage(od, "s.json", b"new")
    stale = od.staging
    od._lock_fd and os.close(od._lock_fd)  # a killed process: lock gone, staging left
    od._lock_fd = None
    od.staging = od.path
    assert stale.is_dir() and (tmp_path / "s.json").read_bytes() == b"old"
    od2 = open_output_dir(tmp_path, ["s.json"], force=False)
    assert not stale.exists()
    od2.abort()
    assert (tmp_path / "s.json").read_bytes() == b"old"


def test_two_writers_cannot_share_a_folder(tmp_path):
    od = open_output_dir(tmp_path, [], force=False)
    with pytest.raises(FormoptError, match="being written by another formopt process"):
        open_output_dir(tmp_path, [], force=False)
    od.abort()
    open_output_dir(tmp_path, [], force=False).abort()


def test_json_nonfinite_numbers_become_null():
    obj = {"a": math.inf, "b": [1.0, -math.inf, math.nan], "c": np.float64("nan"),
           "d": np.array([1.5, np.inf]), "e": np.int64(3), "f": None, "g": "x"}
    text = to_json(obj)
    assert json.loads(text) == {"a": None, "b": [1.0, None, None], "c": None,
                                "d": [1.5, None], "e": 3, "f": None, "g": "x"}
    assert "NaN" not in text and "Infinity" not in text
    assert json_safe((1.0, 2)) == [1.0, 2]


def test_a_user_file_named_like_the_manifest_in_a_subfolder_is_kept(tmp_path):
    (tmp_path / "discrete").mkdir()
    (tmp_path / "discrete" / MANIFEST).write_text("mine")
    with pytest.raises(FormoptError, match="not formopt's manifest"):
        open_output_dir(tmp_path, ["discrete/summary.json"], force=False)
    od = open_output_dir(tmp_path, ["other/summary.json"], force=False)
    _stage(od, "discrete/summary.json", b"{}")  # written where it was not announced
    with pytest.raises(FormoptError, match="not formopt's manifest"):
        od.commit()
    assert (tmp_path / "discrete" / MANIFEST).read_text() == "mine"
    assert not (tmp_path / "discrete" / "summary.json").exists()
