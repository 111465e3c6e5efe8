# PYTHON_ARGCOMPLETE_OK
"""The ``formopt`` command line: parse, dispatch, map errors to exit codes.

The argument contract lives here in one place (docs/cli.md); each command's work is
in :mod:`formopt.commands`, imported lazily so ``formopt --help`` stays fast.
Exit codes: 0 success, 2 bad input (one line on stderr), 1 internal error.
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
import signal
import sys
import textwrap
import warnings
from collections.abc import Sequence

from formopt.exceptions import FormoptError
from formopt.planner.config import KINDS as PLANNER_KINDS

__all__ = ["main", "build_parser"]


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


class _Terminated(BaseException):
    """SIGTERM, raised in the main thread so staged outputs are cleaned up."""


def _on_sigterm(signum: int, frame: object) -> None:
    raise _Terminated


class _StdoutError(Exception):
    """Standard output cannot be written (a full disk, /dev/full, an I/O error)."""


class _GuardedStdout:
    """sys.stdout, with write errors (other than a closed pipe) raised as _StdoutError."""

    def __init__(self, stream: object) -> None:
        self._stream = stream

    def write(self, text: str) -> int:
        try:
            return self._stream.write(text)  # type: ignore[attr-defined]
        except BrokenPipeError:
            raise
        except OSError as exc:
            raise _StdoutError(exc.strerror or str(exc)) from None

    def flush(self) -> None:
        try:
            self._stream.flush()  # type: ignore[attr-defined]
        except BrokenPipeError:
            raise
        except OSError as exc:
            raise _StdoutError(exc.strerror or str(exc)) from None

    def __getattr__(self, name: str) -> object:
        return getattr(self._stream, name)


def _finite_float(text: str) -> float:
    """argparse type: a finite float (``nan``/``inf`` and overflowing text refused)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


_MAPS = ("ROS map_server .yaml (with its PGM/PNG), plain .png/.pgm (with --resolution), "
         "Moving AI .map or .npz")

# One paragraph and two examples per command: what `formopt CMD --help` teaches.
_HELP = {
    "certify": (
        "Certify the uncertainty region of every robot of a formation: the radius, around "
        "its perfect-formation position, that it provably never leaves for any disturbance "
        "within the file's bounds (and, in follow mode, any leader acceleration up to "
        "leader_accel_max). 'exact' (default) is the tightest bound any method can give and "
        "prints a witness disturbance that reaches it; 'paper' is Example 2.10's Lyapunov "
        "bound, 'lemma' Lemma 2.11's composition, 'ellipsoid' an invariant ellipsoid. "
        "The file's keys: docs/guide/formations.md.",
        ["formopt certify examples/paper_triangle.toml",
         "formopt certify examples/v5_follow.toml --method ellipsoid --json"],
    ),
    "flo": (
        "Compute the formation-leader obstacle map (FLO, Theorem 2.4): the map cells where "
        "the leader must not be, because some robot's certified region, grown by its body, "
        "would touch an obstacle. Exact and sound on the grid. MAP: " + _MAPS + "; or a "
        "SCENARIO.toml instead, for exactly the FLO its run plans on. The "
        "output is chosen by the suffix of --out: .npz arrays, a .png figure, or a ROS "
        "map_server .yaml (+ .pgm beside it) for RViz or a Nav2 keepout mask.",
        ["formopt flo examples/maps/paper.yaml --formation examples/paper_triangle.toml "
         "--out flo.png",
         "formopt flo examples/maps/nav2_depot/depot.yaml --formation examples/v5_follow.toml "
         "--out flo.yaml --json"],
    ),
    "navfn": (
        "Compute the navigation function to a goal: the length in metres of the shortest "
        "path from every cell to the goal, with no local minima. Without --formation it is "
        "for a point robot on the map's free cells; with --formation, for the formation's "
        "leader in the free cells of its FLO. 'octile' (default) is exact 8-connected "
        "shortest paths (Moving AI lengths); 'euclidean' is fast marching. MAP: " + _MAPS
        + "; or a SCENARIO.toml instead (no --goal), for the NF its run plans on. --out: "
        ".npz arrays, a .png figure, or a ROS map_server .yaml (+ .pgm).",
        ["formopt navfn examples/maps/paper.yaml --goal 13.05 5.05 --out nf.png",
         "formopt navfn examples/paper.toml --metric euclidean --out nf.yaml --json"],
    ),
    "run": (
        "Simulate a scenario in closed loop: the leader driven by the convergent dynamic "
        "window in its FLO, the followers by their PD control, with the scenario's "
        "disturbances, sensing and robot model, and monitors that check every guarantee "
        "(no collision, every robot inside its certified region). The scenario is checked "
        "first: a start or goal in the FLO, a goal not connected to the start or an "
        "inconsistent planner is refused with one line. --out DIR writes trajectory.npz, "
        "summary.json and figures; --animate adds an MP4 (with ffmpeg) or a GIF. The file's "
        "keys: docs/guide/scenarios.md.",
        ["formopt run examples/paper.toml --out out/paper",
         "formopt run examples/unicycle.toml --planner continuous --animate --out out/uni"],
    ),
    "where": (
        "List admissible leader positions near a point: starts connected to the scenario's "
        "goal and goals connected to its start, exactly as the planner accepts them (outside "
        "the FLO, off its cell boundaries, in one connected free region), nearest first, "
        "with each one's clearance to the FLO. Use it when run refuses a start or goal.",
        ["formopt where examples/turtlebot3_world.toml --near 0 0 --count 3",
         "formopt where examples/paper.toml --min-margin 0.2 --json"],
    ),
    "compare": (
        "Run the discrete, continuous and classic planners on the same scenario and report "
        "them side by side: goal reached, time, path length, clearance, solve times, "
        "fallbacks, and how often the continuous NLP's own solution was at least as good as "
        "the best sampled candidate.",
        ["formopt compare examples/u_trap.toml",
         "formopt compare examples/narrow_passage.toml --out out/compare --json"],
    ),
    "sweep": (
        "Run one base scenario over many variations (a [grid] product and/or seeded "
        "[sample] points of gains, seeds, planners, maps, addressed by dotted paths) on "
        "Dask: a local cluster by default, or a running scheduler. Each run is one row of "
        "DIR/runs.csv keyed by its scenario hash, so rerunning the same command resumes an "
        "interrupted sweep; DIR/report.md summarises success rates. The file's keys: "
        "docs/guide/sweep.md.",
        ["formopt sweep sweep.toml --out results --workers 2",
         "formopt sweep sweep.toml --out results --scheduler tcp://head:8786 --json"],
    ),
    "paper": (
        "Reproduce Section IV of Ögren & Leonard (ICRA 2003) end to end, once with the "
        "paper's bound and once with the exact one: certified regions, FLOs, navigation "
        "function, closed-loop runs (also under the worst-case disturbance), the paper's "
        "figures and report.md with every number and where it comes from.",
        ["formopt paper",
         "formopt paper --out paper-output --force"],
    ),
}


def _command(sub: argparse._SubParsersAction, name: str, summary: str) -> argparse.ArgumentParser:
    """A subcommand whose --help has a description paragraph and two examples."""
    description, examples = _HELP[name]
    epilog = "examples:\n" + "\n".join(f"  {e}" for e in examples)
    return sub.add_parser(name, help=summary, description=textwrap.fill(description, 88),
                          epilog=epilog, formatter_class=argparse.RawDescriptionHelpFormatter)


def _complete_files(action: argparse.Action, *suffixes: str) -> None:
    """Tab completion of file names with these suffixes (argcomplete, when installed)."""
    try:
        from argcomplete.completers import FilesCompleter
    except ImportError:  # completion is a convenience; the CLI works without it
        return
    action.completer = FilesCompleter(suffixes)  # type: ignore[attr-defined]


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser (the stable contract of DESIGN.md)."""
    parser = _Parser(
        prog="formopt",
        description="Certified obstacle avoidance in formation (Ögren & Leonard, ICRA 2003).",
        epilog="Run 'formopt COMMAND --help' for a command's description and examples.\n"
               "Shell completion (bash, zsh): eval \"$(register-python-argcomplete formopt)\"",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    from formopt import __version__

    maps = ("yaml", "png", "pgm", "map", "npz")
    parser.add_argument("--version", action="version", version=f"formopt {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    p = _command(sub, "certify", "certified uncertainty regions from gains and a tree")
    _complete_files(p.add_argument("formation", metavar="FORMATION.toml",
                                   help="formation file (docs/guide/formations.md)"), "toml")
    p.add_argument(
        "--method", choices=("paper", "lemma", "ellipsoid", "exact"), default="exact",
        help="certification method (default: exact)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")

    p = _command(sub, "flo", "formation-leader obstacle map of a map and a formation")
    _complete_files(p.add_argument(
        "map", metavar="MAP|SCENARIO.toml",
        help="a map (needs --formation) or a scenario (the FLO its run uses)"), *maps, "toml")
    _complete_files(p.add_argument("--formation", metavar="FORMATION.toml",
                                   help="the formation (with a MAP)"), "toml")
    p.add_argument("--method", choices=("paper", "lemma", "ellipsoid", "exact"),
                   default=None, help="certification method for the regions (default: exact, "
                   "or the scenario's)")
    p.add_argument("--resolution", type=_finite_float, default=None,
                   help="cell size in m for a plain PNG map")
    p.add_argument("--out", metavar="flo.npz|flo.png|flo.yaml",
                   help="write the FLO: npz arrays, a figure, or ROS map_server YAML + PGM")
    p.add_argument("--heading", type=float, default=None, metavar="DEG",
                   help="rotating scenario: the lifted FLO's bin holding this heading")
    p.add_argument("--all-headings", action="store_true",
                   help="rotating scenario: write every heading/scale bin to --out FLO.npz")
    p.add_argument("--force", action="store_true", help="overwrite an existing output file")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")

    p = _command(sub, "navfn", "navigation function to a goal")
    _complete_files(p.add_argument(
        "map", metavar="MAP|SCENARIO.toml",
        help="a map (needs --goal) or a scenario (the NF its run uses)"), *maps, "toml")
    p.add_argument("--goal", nargs=2, type=_finite_float, default=None, metavar=("X", "Y"),
                   help="the goal in m, map frame (with a MAP)")
    _complete_files(p.add_argument(
        "--formation", metavar="F.toml",
        help="plan for the formation's leader in its FLO (default: a point robot)"), "toml")
    p.add_argument("--method", choices=("paper", "lemma", "ellipsoid", "exact"),
                   default=None, help="certification method with --formation (default: "
                   "exact, or the scenario's)")
    p.add_argument("--metric", choices=("octile", "euclidean"), default="octile",
                   help="octile (8-connected, exact on the grid) or euclidean (fast marching)")
    p.add_argument("--resolution", type=_finite_float, default=None,
                   help="cell size in m for a plain PNG map")
    p.add_argument("--out", metavar="nf.npz|nf.png|nf.yaml",
                   help="write the NF: npz arrays, a figure, or ROS map_server YAML + PGM")
    p.add_argument("--force", action="store_true", help="overwrite an existing output file")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")

    p = _command(sub, "where", "admissible leader starts and goals near a point")
    _complete_files(p.add_argument("scenario", metavar="SCENARIO.toml",
                                   help="scenario file (docs/guide/scenarios.md)"), "toml")
    p.add_argument("--near", nargs=2, type=float, default=None, metavar=("X", "Y"),
                   help="list positions near this point (default: the scenario's start "
                   "for starts, its goal for goals)")
    p.add_argument("--count", type=int, default=5, help="positions per list (default: 5)")
    p.add_argument("--min-margin", type=float, default=0.0, metavar="M",
                   help="only positions at least M m from the FLO (default: 0)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")

    p = _command(sub, "run", "simulate a scenario in closed loop")
    _complete_files(p.add_argument("scenario", metavar="SCENARIO.toml",
                                   help="scenario file (docs/guide/scenarios.md)"), "toml")
    p.add_argument("--planner", choices=PLANNER_KINDS, default=None,
                   help="override the scenario's planner kind")
    p.add_argument("--seed", type=int, default=None, metavar="N",
                   help="override the scenario's [disturbance] seed")
    p.add_argument("--out", metavar="DIR", help="write trajectory.npz, summary.json, figures")
    p.add_argument("--animate", action="store_true",
                   help="also write an animation (MP4 with ffmpeg, else GIF)")
    p.add_argument("--csv", action="store_true",
                   help="also write DIR/trajectory.csv, one row per step and robot (needs --out)")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")
    p.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")

    p = _command(sub, "compare", "discrete vs continuous (and classic) on one scenario")
    _complete_files(p.add_argument("scenario", metavar="SCENARIO.toml",
                                   help="scenario file"), "toml")
    p.add_argument("--out", metavar="DIR", help="write per-planner outputs and figures")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")
    p.add_argument("--json", action="store_true", help="print the comparison as JSON on stdout")

    p = _command(sub, "sweep", "a campaign of runs over gains, seeds, planners, maps")
    _complete_files(p.add_argument("spec", metavar="SWEEP.toml",
                                   help="sweep file (docs/guide/sweep.md)"), "toml")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="sweep directory (runs.csv, runs/, report.md); rerun to resume")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="worker processes of the local Dask cluster (default: the cores)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="use a running Dask scheduler, e.g. tcp://host:8786")
    p.add_argument("--keep", action="store_true",
                   help="also keep each run's trajectory.npz and figures")
    p.add_argument("--force", action="store_true", help="discard a DIR made by another sweep")
    p.add_argument("--json", action="store_true", help="print the counts as JSON on stdout")

    p = _command(sub, "paper", "reproduce the paper's Section IV example end to end")
    p.add_argument("--out", metavar="DIR", default="paper-output",
                   help="output directory (default: paper-output)")
    p.add_argument("--force", action="store_true", help="overwrite existing output files")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``formopt`` console script."""
    parser = build_parser()
    if "_ARGCOMPLETE" in os.environ:  # only while the shell asks for completions
        import argcomplete

        argcomplete.autocomplete(parser)
    args = parser.parse_args(argv)
    if getattr(args, "out", None) == "":
        sys.stderr.write(f"formopt {args.command}: error: --out: expected a path, got ''\n")
        return 2
    numeric: list[str] = []
    stdout = sys.stdout
    with warnings.catch_warnings():
        warnings.showwarning = _warning_printer(numeric)
        previous = _install_sigterm()
        sys.stdout = _GuardedStdout(stdout)  # type: ignore[assignment]
        try:
            try:
                code = _dispatch(args)
                code = _flush_stdout(args.command) or code
            except _Terminated:  # between the command and the end of main
                sys.stderr.write("formopt: terminated\n")
                code = 143
        finally:
            # The previous handler first: a SIGTERM during the clean-up must not escape.
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)
            sys.stdout = stdout
            from formopt.commands._io import abort_open_outputs

            abort_open_outputs()  # staged outputs of a failed or interrupted command
    if code == 0:
        # NumPy's floating-point warnings matter only beside a result, never before an
        # error line (a huge gain overflows on its way to a clear refusal).
        for line in dict.fromkeys(numeric):
            sys.stderr.write(line)
    return code


def _dispatch(args: argparse.Namespace) -> int:
    try:
        module = importlib.import_module(f"formopt.commands.{args.command}")
        return int(module.run(args) or 0)
    except FormoptError as exc:
        sys.stderr.write(f"formopt {args.command}: error: {_one_line(str(exc))}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("formopt: interrupted\n")
        return 130
    except _Terminated:
        sys.stderr.write("formopt: terminated\n")
        return 143
    except BrokenPipeError:
        _silence_stdout()
        return 0
    except _StdoutError as exc:
        _silence_stdout()
        sys.stderr.write(f"formopt {args.command}: error: cannot write to standard output "
                         f"({exc})\n")
        return 2
    except RecursionError as exc:
        return _internal(args.command, exc, trace=False)
    except Exception as exc:  # noqa: BLE001 -- an internal error: exit 1, keep the trace.
        cause = _signal_cause(exc)
        if cause is not None:  # e.g. Ctrl-C inside a C extension's import: ImportError
            sys.stderr.write(f"formopt: {cause[0]}\n")
            return cause[1]
        return _internal(args.command, exc)


def _signal_cause(exc: BaseException) -> tuple[str, int] | None:
    """An interrupt or SIGTERM that an extension wrapped into another exception."""
    seen: set[int] = set()
    e: BaseException | None = exc
    while e is not None and id(e) not in seen:
        seen.add(id(e))
        if isinstance(e, KeyboardInterrupt):
            return "interrupted", 130
        if isinstance(e, _Terminated):
            return "terminated", 143
        e = e.__cause__ or e.__context__
    return None


def _internal(command: str, exc: BaseException, trace: bool = True) -> int:
    if trace:
        import traceback

        traceback.print_exc()
    sys.stderr.write(f"formopt {command}: internal error: {_one_line(str(exc))}\n")
    return 1


def _warning_printer(numeric: list[str]):  # noqa: ANN202 -- warnings.showwarning's type
    """Warnings are one plain line; NumPy's RuntimeWarnings are held until success."""

    def show(message, category, filename, lineno, file=None, line=None) -> None:  # noqa: ANN001
        text = f"formopt: warning: {_one_line(str(message))}\n"
        if issubclass(category, RuntimeWarning):
            numeric.append(text)
        else:
            sys.stderr.write(text)

    return show


def _install_sigterm():  # noqa: ANN202
    """SIGTERM cleans up like Ctrl-C (only possible from the main thread)."""
    try:
        return signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread (e.g. an embedding application)
        return None


def _flush_stdout(command: str) -> int:
    """Flush stdout now, so a write error (e.g. /dev/full) is an exit 2 line, not noise
    at interpreter shutdown."""
    try:
        sys.stdout.flush()
    except BrokenPipeError:
        _silence_stdout()
    except _StdoutError as exc:
        _silence_stdout()
        sys.stderr.write(f"formopt {command}: error: cannot write to standard output "
                         f"({exc})\n")
        return 2
    return 0


def _silence_stdout() -> None:
    """Point stdout at /dev/null so the interpreter's final flush cannot fail again."""
    try:
        fd = os.open(os.devnull, os.O_WRONLY)
        os.dup2(fd, sys.stdout.fileno())
        os.close(fd)
    except (OSError, ValueError, AttributeError):
        pass


def _one_line(message: str) -> str:
    return " ".join(message.split())


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
