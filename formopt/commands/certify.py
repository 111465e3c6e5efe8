"""``formopt certify FORMATION.toml [--method ...] [--json]``: print certified regions."""

from __future__ import annotations

import argparse
import sys

from formopt.certify import Certificate, certify
from formopt.certify.progress import heartbeat
from formopt.commands._io import print_json
from formopt.formation import load_formation

__all__ = ["run", "format_table", "format_pairs"]


def format_table(cert: Certificate) -> str:
    """A readable table of a certificate (one row per robot)."""
    head = (f"{'robot':<12} {'radius m':>10} {'witness m':>10} {'offset x':>9} "
            f"{'offset y':>9} {'body m':>7} {'accel m/s2':>11}")
    lines = [f"method: {cert.method}   mode: {cert.mode}", head, "-" * len(head)]
    for i, name in enumerate(cert.names):
        lb = cert.lower_bound[i]
        x, y = cert.offset_from_leader[i]
        lines.append(
            f"{name:<12} {cert.radius[i]:>10.4f} {'-' if lb is None else f'{lb:.4f}':>10} "
            f"{x:>9.3f} {y:>9.3f} {cert.body_radius[i]:>7.3f} {cert.accel_bound[i]:>11.3f}"
        )
    lines.extend(format_pairs(cert))
    lines.append("assumptions:")
    lines.extend(f"  - {a}" for a in cert.assumptions)
    return "\n".join(lines)


def format_pairs(cert: Certificate, show: int = 10) -> list[str]:
    """The pairs summary: the closest certified gap, one warning per pair that may touch."""
    if not cert.pairs:
        return []
    ranked = cert.closest_pairs()
    close = ranked[0]
    lines = [f"robot pairs: {len(ranked)}, smallest certified gap {close.min_distance_m:.4f} m "
             f"({close.a}-{close.b}; bound on the pair's deviation {close.radius:.4f} m)"]
    touching = [p for p in ranked if p.min_distance_m < 0]
    for p in touching[:show]:
        lines.append(
            f"WARNING: robots {p.a!r} and {p.b!r} may touch: certified min distance "
            f"{p.min_distance_m:.4f} m = nominal {p.nominal_distance_m:.4f} - deviation "
            f"{p.radius:.4f} - bodies; contact cannot be excluded")
    if len(touching) > show:
        lines.append(f"WARNING: ... and {len(touching) - show} more pairs may touch")
    return lines


def run(args: argparse.Namespace) -> int:
    """Load the formation, certify it, print a table or the JSON object of DESIGN.md."""
    formation = load_formation(args.formation)
    with heartbeat(f"formopt certify: {args.method}, {formation.n} robots"):
        cert = certify(formation, method=args.method)
    if args.json:
        print_json(cert.to_dict())
    else:
        sys.stdout.write(format_table(cert) + "\n")
    return 0
