"""``formopt certify``: the table, the JSON contract, and bad input of every kind."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from formopt.cli import main

TRIANGLE = "examples/paper_triangle.toml"


def test_table_by_default(capsys):
    assert main(["certify", TRIANGLE]) == 0
    out = capsys.readouterr().out
    assert "method: exact" in out and "left" in out and "0.0579" in out


@pytest.mark.parametrize("method", ["paper", "lemma", "ellipsoid", "exact"])
def test_json_is_exactly_the_design_object(method, capsys):
    assert main(["certify", TRIANGLE, "--method", method, "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert set(d) == {"method", "mode", "robots", "pairs", "certificate"}
    assert d["method"] == method and d["mode"] == "broadcast"
    assert [(p["a"], p["b"]) for p in d["pairs"]] == [("leader", "left"), ("leader", "right"),
                                                      ("left", "right")]
    for p in d["pairs"]:
        assert set(p) == {"a", "b", "nominal_distance_m", "radius", "lower_bound",
                          "min_distance_m"}
    assert [r["name"] for r in d["robots"]] == ["leader", "left", "right"]
    for r in d["robots"]:
        assert set(r) == {"name", "radius", "lower_bound", "offset_from_leader",
                          "body_radius", "accel_bound"}
    assert d["robots"][0]["radius"] == 0.0
    if method == "paper":
        assert d["robots"][1]["radius"] == pytest.approx(0.375, abs=1e-15)
        assert d["robots"][1]["lower_bound"] is None
    if method == "exact":
        assert d["robots"][1]["lower_bound"] <= d["robots"][1]["radius"]


V5 = "tests/data/v5_follow.toml"


def test_text_output_warns_on_pairs_that_may_touch(capsys):
    # issue 10's V: kp = kd = 2, K = 0.05, bodies 0.18 m, spacing 1 m, follow mode
    assert main(["certify", V5, "--method", "ellipsoid"]) == 0
    out = capsys.readouterr().out
    assert "WARNING: robots 'L1' and 'L2' may touch" in out
    assert "WARNING: robots 'R1' and 'R2' may touch" in out
    assert main(["certify", V5]) == 0  # exact bounds each pair's difference itself
    out = capsys.readouterr().out
    assert "WARNING" not in out and "smallest certified gap 0.2" in out


def _bad(tmp_path, text: str) -> str:
    p = tmp_path / "f.toml"
    p.write_text(text)
    return str(p)


GOOD = """mode = "broadcast"
leader_accel_max = 0.5
[[robots]]
name = "a"
[[robots]]
name = "b"
parent = "a"
offset = [-1.0, 0.0]
kp = 1.0
kd = 1.0
disturbance = 0.1
"""


@pytest.mark.parametrize("text", [
    "this is [not toml",
    GOOD.replace("kp = 1.0", "kp = -1.0"),
    GOOD.replace('parent = "a"', 'parent = "zz"'),
    GOOD.replace("disturbance = 0.1", "disturbance = 0.1\ncolour = 3"),
    GOOD.replace('mode = "broadcast"', 'mode = "swarm"'),
])
def test_bad_formation_is_one_line_exit_2(tmp_path, capsys, text):
    assert main(["certify", _bad(tmp_path, text)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("formopt certify: error:")


def test_missing_file_exit_2(capsys):
    assert main(["certify", "no/such/file.toml"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no such formation file" in err[0]


def test_unknown_method_exit_2(capsys):
    with pytest.raises(SystemExit) as info:
        main(["certify", TRIANGLE, "--method", "magic"])
    assert info.value.code == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_console_entry_point_subprocess():
    res = subprocess.run([sys.executable, "-m", "formopt", "certify", TRIANGLE, "--json",
                          "--method", "paper"], capture_output=True, text=True)
    assert res.returncode == 0
    assert json.loads(res.stdout)["robots"][2]["radius"] == pytest.approx(0.375)
    res = subprocess.run([sys.executable, "-m", "formopt", "certify", "nope.toml"],
                         capture_output=True, text=True)
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1


def test_more_robots_than_supported_is_refused_with_the_limit(tmp_path, capsys):
    from formopt.certify import MAX_ROBOTS

    lines = ['leader_accel_max = 0.5', '[[robots]]', 'name = "r0"']
    for i in range(1, MAX_ROBOTS + 1):
        lines += ["[[robots]]", f'name = "r{i}"', 'parent = "r0"', f"offset = [-1.0, {i}.0]",
                  "kp = 1.0", "kd = 1.0"]
    p = tmp_path / "big.toml"
    p.write_text("\n".join(lines))
    assert main(["certify", str(p), "--method", "paper"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"above the supported {MAX_ROBOTS}" in err


def test_heartbeat_reports_long_computations():
    import io
    import time

    from formopt.certify.progress import heartbeat

    out = io.StringIO()
    with heartbeat("work", stream=out, after_s=0.05, every_s=0.05, enabled=True):
        time.sleep(0.2)
    assert out.getvalue().startswith("work: 0 s elapsed...")
    quiet = io.StringIO()
    with heartbeat("work", stream=quiet, after_s=0.05):  # not a terminal: silent
        time.sleep(0.1)
    assert quiet.getvalue() == ""
