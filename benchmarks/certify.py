"""Benchmark of ``certify(formation, "exact")`` against a naive per-pair quadrature.

Cases: chains and random trees of 10, 50 and 200 robots (``verification.cases``). The
baseline integrates every ``‖g_ij‖₁`` separately with :func:`scipy.integrate.quad` on the
pair's own path chain (``verification.certify_recheck.l1_quad``), in the same process;
for large cases it is timed on a random sample of pairs and extrapolated (said so in the
output). Targets: a 50-robot tree in ≤ 1 s, 200 robots in ≤ 10 s. ``responses`` is the
number of distinct impulse responses computed (pairs with equal gain signatures share
one); ``--unshared`` also times ``exact`` with sharing off, in the same process.

Run from the repository root: ``python -m benchmarks.certify [--skip-chain-200]
[--unshared]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from formopt.certify import certify
from formopt.certify.exact import certify_exact
from verification.cases import chain, random_tree
from verification.certify_recheck import l1_quad, pair_system

TARGETS = {50: 1.0, 200: 10.0}


def baseline(formation, cert, *, max_pairs: int, budget_s: float,
             rng) -> tuple[float, int, int, float]:
    """Seconds for all pairs (extrapolated if sampled), pairs, sampled, worst excess.

    Pairs are taken in random order until ``max_pairs`` or ``budget_s`` is reached.
    """
    pairs = [(formation.index(name), formation.index(ch), bounds)
             for name, per in cert.data["l1_bounds"].items() for ch, bounds in per.items()]
    order = rng.permutation(len(pairs))
    horizon = float(cert.data["horizon_s"])
    worst = 0.0
    done = 0
    t0 = time.perf_counter()
    for k in order:
        if done >= max_pairs or time.perf_counter() - t0 > budget_s:
            break
        i, j, (lo, up) = pairs[k]
        done += 1
        A, b, c = pair_system(formation, i, j, "y")
        value, err = l1_quad(A, b, c, horizon, piece=1.0 / np.abs(np.linalg.eigvals(A)).max())
        # the certified interval must contain the quadrature value (up to its error)
        worst = max(worst, (value - err - up) / up, (lo - value - err) / lo)
    spent = time.perf_counter() - t0
    return spent * len(pairs) / done, len(pairs), done, worst


def main(argv: list[str] | None = None) -> int:
    """Print one table row per case."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-chain-200", action="store_true",
                        help="skip the 200-robot chain (minutes: string instability)")
    parser.add_argument("--max-pairs", type=int, default=15,
                        help="pairs timed for the baseline before extrapolating")
    parser.add_argument("--budget", type=float, default=60.0,
                        help="seconds of baseline per case before extrapolating")
    parser.add_argument("--unshared", action="store_true",
                        help="also time exact without sharing equal-signature responses")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(0)
    extra = " unshared s | sharing gain |" if args.unshared else ""
    print("| case | robots | exact s | pairs | responses | baseline s | speedup | target | "
          "max radius m | containment |" + extra)
    print("|---|---:|---:|---:|---:|---:|---:|---|---:|---|" + ("---:|---:|" if extra else ""))
    for n in (10, 50, 200):
        for kind, formation in (("tree", random_tree(n, 0)), ("chain", chain(n))):
            if kind == "chain" and n == 200 and args.skip_chain_200:
                continue
            t0 = time.perf_counter()
            cert = certify(formation, "exact")
            exact_s = time.perf_counter() - t0
            base_s, pairs, sampled, worst = baseline(
                formation, cert, max_pairs=args.max_pairs, budget_s=args.budget, rng=rng)
            target = TARGETS.get(n)
            met = "-" if target is None else ("met" if exact_s <= target else "MISSED")
            note = "" if sampled == pairs else f" (from {sampled})"
            tail = ""
            if args.unshared:
                t0 = time.perf_counter()
                alone = certify_exact(formation, share=False)
                alone_s = time.perf_counter() - t0
                # sharing only skips recomputing identical quantities: same witness
                same = np.allclose(alone.lower_bound, cert.lower_bound, rtol=1e-9)
                tail = f" {alone_s:.2f} | {alone_s / exact_s:.1f}x{'' if same else ' DIFFER'} |"
            print(f"| {kind} | {n} | {exact_s:.2f} | {pairs} | {cert.data['responses']} | "
                  f"{base_s:.1f}{note} | "
                  f"{base_s / exact_s:.0f}x | {met} | {max(cert.radius):.4g} | "
                  f"{'ok' if worst <= 1e-9 else f'VIOLATED {worst:.1e}'} |{tail}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
