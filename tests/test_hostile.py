"""Hostile and broken inputs against the CLI (issue 10): one line on stderr, exit 2, no
traceback, nothing a user wrote changed; outputs survive kills; limits hold."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from formopt.cli import main
from formopt.grid import OccupancyGrid, save_npz

ROOT = Path(__file__).resolve().parent.parent
BIG = "1" + "0" * 400  # an integer no float can hold

FORMATION = """\
mode = "broadcast"
leader_accel_max = 1.0

[[robots]]
name = "leader"
body_radius = 0.1

[[robots]]
name = "left"
parent = "leader"
offset = [-0.5, 0.3]
kp = 2.0
kd = 2.0
disturbance = 0.01
body_radius = 0.1
"""

SCENARIO = """\
map = "map.npz"
start = [1.5, 1.5]
goal = [3.0, 1.5]
formation = "f.toml"
duration_s = 2.0
dt_s = 0.01

[planner]
kind = "discrete"
control_period_s = 0.1
speed_max = 1.0
kp = 1.0
"""

MAP_YAML = """\
image: map.pgm
resolution: 0.1
origin: [0.0, 0.0, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
"""


@pytest.fixture()
def work(tmp_path, monkeypatch):
    """A folder with a 4 x 3 m free map (npz), a 3 x 3 m one (PGM + YAML), a formation
    and a scenario."""
    monkeypatch.chdir(tmp_path)
    save_npz(tmp_path / "map.npz", OccupancyGrid(np.zeros((30, 40), bool), 0.1))
    from PIL import Image

    Image.fromarray(np.full((30, 30), 254, np.uint8)).save(tmp_path / "map.pgm")
    (tmp_path / "map.yaml").write_text(MAP_YAML)
    (tmp_path / "f.toml").write_text(FORMATION)
    (tmp_path / "s.toml").write_text(SCENARIO)
    return tmp_path


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text, old
    path.write_text(text.replace(old, new))


def _tree(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` with its SHA-256 (links by their target text)."""
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_symlink():
            out[str(p.relative_to(folder))] = "-> " + os.readlink(p)
        elif p.is_file():
            out[str(p.relative_to(folder))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def _refused(argv: list[str], capsys, match: str) -> str:
    """Run the CLI in-process: exit 2, exactly one stderr line containing ``match``."""
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's usage errors
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.endswith("\n"), err
    assert "Traceback" not in err and "error:" in err, err
    assert match in err, err
    return err


# --- Tracebacks, exhaustion, messages, accepted-but-wrong: one table -------------------
def _formation(work: Path, old: str, new: str) -> list[str]:
    _edit(work / "f.toml", old, new)
    return ["certify", "f.toml"]


def _scenario(work: Path, old: str, new: str) -> list[str]:
    _edit(work / "s.toml", old, new)
    return ["run", "s.toml"]


def _yaml(work: Path, old: str, new: str) -> list[str]:
    _edit(work / "map.yaml", old, new)
    return ["flo", "map.yaml", "--formation", "f.toml"]


def _npz(work: Path, **arrays) -> list[str]:
    base = {"occupied": np.zeros((30, 30), bool), "resolution": np.float64(0.1),
            "origin": np.zeros(2)}
    base.update(arrays)
    np.savez(work / "m.npz", **base)
    return ["flo", "m.npz", "--formation", "f.toml"]


def _write(work: Path, name: str, data: bytes | str, argv: list[str]) -> list[str]:
    p = work / name
    p.write_bytes(data.encode() if isinstance(data, str) else data)
    return argv


def _robots(n: int) -> str:
    lines = ['leader_accel_max = 1.0', '[[robots]]', 'name = "r0"']
    for i in range(1, n):
        lines += ["[[robots]]", f'name = "r{i}"', 'parent = "r0"', f"offset = [{i}.0, 0.0]",
                  "kp = 1.0", "kd = 1.0"]
    return "\n".join(lines) + "\n"


CASES = {
    # integers too large for a float, in every kind of numeric field
    "huge-int-kp": (lambda w: _formation(w, "kp = 2.0", f"kp = {BIG}"), "64-bit"),
    "huge-int-offset": (lambda w: _formation(w, "[-0.5, 0.3]", f"[{BIG}, 0.3]"), "64-bit"),
    "huge-int-accel": (lambda w: _formation(w, "leader_accel_max = 1.0",
                                            f"leader_accel_max = {BIG}"), "64-bit"),
    "huge-int-duration": (lambda w: _scenario(w, "duration_s = 2.0", f"duration_s = {BIG}"),
                          "64-bit"),
    "huge-int-planner-kp": (lambda w: _scenario(w, "kp = 1.0", f"kp = {BIG}"), "64-bit"),
    "huge-int-range": (lambda w: _scenario(w, "[planner]", f"[sensor]\nrange_m = {BIG}\n"
                                                           "[planner]"), "64-bit"),
    "huge-int-yaml-resolution": (lambda w: _yaml(w, "resolution: 0.1", f"resolution: {BIG}"),
                                 "resolution"),
    "huge-int-yaml-origin": (lambda w: _yaml(w, "[0.0, 0.0, 0.0]", f"[{BIG}, 0.0, 0.0]"),
                             "origin"),
    "huge-int-heading-weight": (lambda w: _scenario(w, "kp = 1.0", f"kp = 1.0\n"
                                                    f"heading_weight = {BIG}"), "64-bit"),
    "huge-int-unicycle-mass": (lambda w: _scenario(w, "[planner]", "[robot]\noffset_m = 0.1\n"
                                                   f"mass = {BIG}\n[planner]"), "robot.mass"),
    # shapes and types
    "offset-table": (lambda w: _formation(w, "offset = [-0.5, 0.3]",
                                          "offset = {x = -1.5, y = 0.75}"), "2-vector"),
    "extreme-gains": (lambda w: _formation(w, "kp = 2.0\nkd = 2.0", "kp = 1e12\nkd = 1e-12"),
                      "kp must be in"),
    "offset-1e300": (lambda w: _formation(w, "[-0.5, 0.3]", "[1e300, 0.3]"), "at most"),
    "body-1e6": (lambda w: _formation(w, "body_radius = 0.1\n\n[[robots]]",
                                      "body_radius = 1e6\n\n[[robots]]"), "at most"),
    "duration-1e308": (lambda w: _scenario(w, "duration_s = 2.0", "duration_s = 1e308"),
                       "at most"),
    "range-1e308": (lambda w: _scenario(w, "[planner]", "[sensor]\nrange_m = 1e308\n"
                                                        "[planner]"), "at most"),
    "resolution-1e-320": (lambda w: ["flo", "map.pgm", "--formation", "f.toml",
                                     "--resolution", "1e-320"], "resolution in"),
    "yaml-resolution-1e-5": (lambda w: _yaml(w, "resolution: 0.1", "resolution: 0.00001"),
                             "resolution in"),
    "yaml-string-resolution": (lambda w: _yaml(w, "resolution: 0.1", "resolution: '0.1'"),
                               "resolution"),
    "npz-string-resolution": (lambda w: _npz(w, resolution=np.array("0.1")), "real numbers"),
    "npz-complex-resolution": (lambda w: _npz(w, resolution=np.complex128(0.1)),
                               "real numbers"),
    "npz-string-origin": (lambda w: _npz(w, origin=np.array(["a", "b"])), "real numbers"),
    "npz-unknown-strings": (lambda w: _npz(w, unknown=np.full((30, 30), "a")), "bool array"),
    "movingai-height-1e8": (lambda w: _write(w, "h.map", "type octile\nheight 99999999\n"
                                             "width 99999999\nmap\n",
                                             ["flo", "h.map", "--formation", "f.toml"]),
                            "at most 16000000 cells"),
    "npz-truncated": (lambda w: _write(w, "t.npz", (w / "map.npz").read_bytes()[:200],
                                       ["flo", "t.npz", "--formation", "f.toml"]),
                      "truncated or different"),
    "npy-renamed-npz": (lambda w: (np.save(w / "a.npy", np.zeros(3)),
                                   os.replace(w / "a.npy", w / "a.npz"),
                                   ["flo", "a.npz", "--formation", "f.toml"])[-1],
                        "truncated or different"),
    "pgm-20000-squared": (lambda w: _write(w, "big.pgm", b"P5\n20000 20000\n255\n" + b"\0" * 64,
                                           ["flo", "big.pgm", "--formation", "f.toml",
                                            "--resolution", "0.1"]), "at most 16000000"),
    "toml-nested-50000": (lambda w: _write(w, "deep.toml", "a = " + "[" * 50000 + "]" * 50000,
                                           ["certify", "deep.toml"]), "not valid TOML"),
    # small inputs that would exhaust memory or hang
    "yaml-alias-bomb": (lambda w: _write(w, "bomb.yaml", MAP_YAML + "".join(
        f"l{i}: &l{i} [" + ", ".join([f"*l{i - 1}" if i else '"lol"'] * 9) + "]\n"
        for i in range(9)), ["flo", "bomb.yaml", "--formation", "f.toml"]), "aliases"),
    "planner-angles-1e6": (lambda w: _scenario(w, "kp = 1.0", "kp = 1.0\nangles = 1000000"),
                           "100000"),
    "planner-arc-pieces-1e6": (lambda w: _scenario(w, "kp = 1.0", "kp = 1.0\n"
                                                   "arc_pieces = 1000000"), "arc_pieces"),
    "sensor-range-1e4": (lambda w: _scenario(w, "[planner]", "[sensor]\nrange_m = 1e4\n"
                                                             "[planner]"), "samples per scan"),
    "speed-max-1e4": (lambda w: _scenario(w, "speed_max = 1.0", "speed_max = 1e4"),
                      "braking-path samples"),
    "flo-kernel-too-large": (lambda w: _formation(w, "body_radius = 0.1\n\n[[robots]]",
                                                  "body_radius = 9000.0\n\n[[robots]]")[:0] +
                             ["flo", "map.npz", "--formation", "f.toml"], "4000000 cells"),
    "gains-damping-100": (lambda w: _formation(w, "kp = 2.0\nkd = 2.0", "kp = 1.0\nkd = 200.0"),
                          "damping ratio"),
    "dt-1e-7": (lambda w: _scenario(w, "dt_s = 0.01", "dt_s = 1e-7"), "2000000"),
    "robots-10000": (lambda w: _write(w, "many.toml", _robots(10_000), ["certify", "many.toml"]),
                     "at most 2000 robots"),
    "formation-fifo": (lambda w: (os.mkfifo(w / "fifo.toml"), ["certify", "fifo.toml"])[-1],
                       "a FIFO"),
    "map-fifo": (lambda w: (os.mkfifo(w / "fifo.yaml"),
                            ["flo", "fifo.yaml", "--formation", "f.toml"])[-1], "a FIFO"),
    "map-dev-zero": (lambda w: ((w / "zero.map").symlink_to("/dev/zero"),
                                ["flo", "zero.map", "--formation", "f.toml"])[-1], "a device"),
    "map-is-directory": (lambda w: ((w / "d.yaml").mkdir(),
                                    ["flo", "d.yaml", "--formation", "f.toml"])[-1],
                         "a directory"),
    # messages
    "movingai-height-minus-3": (lambda w: _write(w, "m.map", "type octile\nheight -3\n"
                                                 "width 4\nmap\n....\n",
                                                 ["flo", "m.map", "--formation", "f.toml"]),
                                "positive integer height"),
    "nan-goal": (lambda w: ["navfn", "map.npz", "--goal", "nan", "1"], "finite number"),
    "robot-name-newline": (lambda w: _formation(w, 'name = "left"', 'name = "le\\nft"'),
                           "expected an identifier"),
    "robot-name-ansi": (lambda w: _formation(w, 'name = "left"', 'name = "\\u001b[31mred"'),
                        "expected an identifier"),
    # accepted but wrong
    "goal-tolerance-1e9": (lambda w: _scenario(w, "dt_s = 0.01", "dt_s = 0.01\n"
                                               "goal_tolerance_m = 1e9"), "goal_tolerance_m"),
    "goal-tolerance-covers-start": (lambda w: _scenario(w, "goal = [3.0, 1.5]",
                                                        "goal = [1.8, 1.5]\n"
                                                        "goal_tolerance_m = 0.35"),
                                    "start-goal distance"),
    "same-offset": (lambda w: _write(w, "twins.toml", FORMATION + FORMATION.split(
        "\n\n", 2)[2].replace('"left"', '"twin"'), ["certify", "twins.toml"]),
                    "same position as robot 'left'"),
    "out-empty": (lambda w: ["flo", "map.npz", "--formation", "f.toml", "--out", ""],
                  "--out"),
    "out-unwritable-folder": (lambda w: ["run", "s.toml", "--out", "/proc/self"], "cannot"),
    "paper-inputs-is-a-file": (lambda w: ((w / "p").mkdir(), (w / "p" / "inputs").write_text(
        "mine"), ["paper", "--out", "p"])[-1], "not a directory"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_hostile_input_is_one_line_exit_2_and_changes_nothing(case, work, capsys):
    build, match = CASES[case]
    argv = build(work)
    before = _tree(work)
    t0 = time.perf_counter()
    _refused(argv, capsys, match)
    assert time.perf_counter() - t0 < 20  # refused, not computed
    assert _tree(work) == before


@pytest.mark.parametrize("command", ["flo", "navfn"])
def test_out_file_is_written_under_exactly_its_name_once(command, work, capsys):
    extra = ["--formation", "f.toml"] if command == "flo" else ["--goal", "3.0", "1.5"]
    argv = [command, "map.npz", *extra, "--out", "x.NPZ"]
    assert main(argv) == 0
    assert sorted(p.name for p in work.glob("x.*")) == ["x.NPZ"]
    with np.load(work / "x.NPZ") as z:
        assert "resolution" in z.files
    capsys.readouterr()
    before = _tree(work)
    _refused(argv, capsys, "exists; pass --force")
    assert _tree(work) == before
    assert main([*argv, "--force"]) == 0


def test_single_out_file_never_replaces_a_run_figure(work, capsys):
    assert main(["run", "s.toml", "--out", "o"]) == 0
    capsys.readouterr()
    before = _tree(work / "o")
    _refused(["flo", "map.npz", "--formation", "f.toml", "--out", "o/run.png"], capsys,
             "exists; pass --force")
    assert _tree(work / "o") == before
    # A rerun into its own folder replaces its own unchanged files without --force.
    assert main(["run", "s.toml", "--out", "o"]) == 0
    assert _consistent(work / "o") == "complete"


def test_yaml_and_movingai_errors_never_echo_the_file(work, capsys):
    secret = "AKIA-SECRET-TOKEN-1234"
    (work / "creds.yaml").write_text(f"password: {secret}\nimage: [{secret}]\n")
    (work / "creds.map").write_text(f"{secret} {secret} {secret}\n")
    (work / "bad.yaml").write_text(f"key: [{secret}\n")
    (work / "origin.yaml").write_text(MAP_YAML.replace("[0.0, 0.0, 0.0]", f"[{secret}, 0, 0]"))
    for name in ("creds.yaml", "creds.map", "bad.yaml", "origin.yaml"):
        err = _refused(["flo", name, "--formation", "f.toml"], capsys, name)
        assert secret not in err
    err = _refused(["flo", "bad.yaml", "--formation", "f.toml"], capsys, "line")
    assert "column" in err


def test_robot_names_are_never_printed_raw(work, capsys):
    _formation(work, 'name = "left"', 'name = "\\u001b[2J\\nboom"')
    err = _refused(["certify", "f.toml"], capsys, "identifier")
    assert "\x1b" not in err and "\\x1b" in err


def test_numpy_warnings_never_precede_the_error_line(work, capsys):
    import warnings

    from formopt.commands import certify as certify_cmd

    def noisy(args):
        warnings.warn("overflow encountered in multiply", RuntimeWarning, stacklevel=1)
        from formopt.exceptions import CertificationError

        raise CertificationError("exact: no certificate")

    real = certify_cmd.run
    certify_cmd.run = noisy
    try:
        _refused(["certify", "f.toml"], capsys, "no certificate")
    finally:
        certify_cmd.run = real


def test_limits_allow_the_examples(capsys):
    # Every example scenario still loads under the limits (none is near them).
    from formopt.scenario import load_scenario

    for p in sorted((ROOT / "examples").glob("*.toml")):
        text = p.read_text()
        if "start" in text and "goal" in text:
            load_scenario(p)


# --- /dev/full, kills, two writers: real processes ----------------------------------
def _formopt(*args: str, **kw) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-m", "formopt", *args], env=env,
                            stderr=subprocess.PIPE, text=True, **kw)


def test_stdout_dev_full_is_one_line_exit_2(work):
    with open("/dev/full", "w") as full:
        p = _formopt("certify", "f.toml", "--json", stdout=full, cwd=work)
        _, err = p.communicate(timeout=60)
    assert p.returncode == 2, err
    assert err.count("\n") == 1 and "standard output" in err and "Traceback" not in err


def _consistent(folder: Path) -> str:
    """'absent', 'complete' (every manifest entry matches, nothing unlisted) or
    'incomplete' (the manifest says so). Anything else fails the test."""
    names = {p.name for p in folder.iterdir() if not p.name.startswith(".")} \
        if folder.exists() else set()
    manifest = folder / ".formopt-manifest.json"
    if not manifest.exists():
        assert not names, f"outputs without a manifest: {names}"
        return "absent"
    m = json.loads(manifest.read_text())
    if not m["complete"]:
        return "incomplete"
    assert names == set(m["files"]), (names, m["files"])
    for name, digest in m["files"].items():
        assert hashlib.sha256((folder / name).read_bytes()).hexdigest() == digest, name
    return "complete"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL])
def test_killed_run_leaves_old_new_or_visibly_incomplete(work, sig):
    _edit(work / "s.toml", "duration_s = 2.0", "duration_s = 6.0")
    out = work / "out"
    first = _formopt("run", "s.toml", "--out", str(out), cwd=work)
    assert first.wait(timeout=300) == 0, first.stderr.read()
    old = _tree(out)
    assert _consistent(out) == "complete"
    states = []
    for delay in (0.8, 2.0, 4.0):
        p = _formopt("run", "s.toml", "--out", str(out), cwd=work, stdout=subprocess.DEVNULL)
        time.sleep(delay)
        p.send_signal(sig)
        _, err = p.communicate(timeout=300)
        assert "Traceback" not in err, err
        state = _consistent(out)
        states.append((delay, p.returncode, state))
        assert state in ("complete", "incomplete")
        if state == "complete" and p.returncode != 0:
            # killed before its commit: the old result, untouched
            assert {k: v for k, v in _tree(out).items() if not k.startswith(".")} == \
                {k: v for k, v in old.items() if not k.startswith(".")}
    assert any(code != 0 for _, code, _ in states), states  # some kill hit a running run
    # Staging folders of killed runs are removed by the next run.
    last = _formopt("run", "s.toml", "--out", str(out), cwd=work, stdout=subprocess.DEVNULL)
    assert last.wait(timeout=300) == 0
    assert _consistent(out) == "complete" and not list(out.glob(".formopt-staging-*")), states


def test_two_runs_into_one_folder_cannot_both_succeed(work):
    out = work / "out"
    a = _formopt("run", "s.toml", "--out", str(out), cwd=work, stdout=subprocess.PIPE)
    time.sleep(0.3)
    b = _formopt("run", "s.toml", "--out", str(out), cwd=work, stdout=subprocess.PIPE)
    (_, err_b), (_, err_a) = b.communicate(timeout=300), a.communicate(timeout=300)
    codes = sorted((a.returncode, b.returncode))
    assert codes == [0, 2], (err_a, err_b)
    loser = err_b if b.returncode == 2 else err_a
    assert "being written by another formopt process" in loser and loser.count("\n") == 1
    assert _consistent(out) == "complete"


def _strict(text: str):
    def refuse(name):
        raise AssertionError(f"non-standard JSON constant {name}")

    return json.loads(text, parse_constant=refuse)


def test_run_without_an_admissible_step_writes_valid_json(work, capsys, monkeypatch):
    # The last control step had no admissible candidate (its value is inf, as seen with
    # unicycles): --json and summary.json must still be strict JSON, with null there.
    import formopt.simulate as sim

    real = sim.simulate

    def no_admissible_last_step(*args, **kwargs):
        result = real(*args, **kwargs)
        values = np.array(result.leader_plan_values, dtype=float)
        values[-1] = np.inf
        object.__setattr__(result, "leader_plan_values", values)
        return result

    monkeypatch.setattr(sim, "simulate", no_admissible_last_step)
    assert main(["run", "s.toml", "--json", "--out", "o"]) == 0
    printed = _strict(capsys.readouterr().out)
    written = _strict((work / "o" / "summary.json").read_text())
    assert printed["final_value"] is None and written["final_value"] is None
