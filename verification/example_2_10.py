"""Example 2.10 reproduced, and the four methods compared on the example formations.

1. The paper's argument in exact rational arithmetic: for ``kp = kd = 1`` the paper's
   ``V`` has ``P = [[3/2, 1/2], [1/2, 3/2]]``, ``AᵀP + PA = -Q₀``, eigenvalues 1 and 2,
   ``‖2Pb‖² = 10``, invariant level ``80 ‖u‖²``, so ``‖x‖² ≤ 80 ‖u‖² ≤ 81 ‖u‖²``: the
   paper's ``‖r‖ ≤ 9 ‖u‖`` and, with ``‖u‖ ≤ 1/24``, ``3/8`` m.
2. ``formopt.certify`` must give the same: ``gain_paper = 9`` and 3/8 on the triangle.
3. The comparison table (largest radius over the robots, m) of the four methods on the
   paper's triangle, the 5-robot chain and the 7-robot tree, in both modes.

Run ``python -m verification.example_2_10``; it prints the Markdown table used in
``docs/theory/certification.md`` and exits 1 if a reproduction fails.
"""

from __future__ import annotations

import sys
from dataclasses import replace
from fractions import Fraction
from pathlib import Path

from formopt.certify import METHODS, certify
from formopt.formation import Formation, load_formation

__all__ = ["paper_argument_exact", "reproduce", "comparison_rows", "markdown_table", "main"]

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
FILES = ("paper_triangle.toml", "chain5.toml", "tree7.toml")


def paper_argument_exact() -> dict:
    """Example 2.10's constants for ``kp = kd = 1``, in exact rationals."""
    h = Fraction(1, 2)
    P = [[3 * h, h], [h, 3 * h]]           # V = ½(r+ṙ)² + r² + ṙ²
    A = [[0, 1], [-1, -1]]
    lyap = [[sum(A[k][i] * P[k][j] + P[i][k] * A[k][j] for k in range(2)) for j in range(2)]
            for i in range(2)]
    q0 = [[1, h], [h, 2]]
    # eigenvalues of P: roots of λ² - tr λ + det
    tr, det = P[0][0] + P[1][1], P[0][0] * P[1][1] - P[0][1] ** 2
    disc = tr * tr - 4 * det                # a perfect square here: 1
    lam_min, lam_max = (tr - 1) / 2, (tr + 1) / 2
    two_pb_sq = (2 * P[0][1]) ** 2 + (2 * P[1][1]) ** 2
    decay = h
    # invariant level λ_max ρ², ρ² = ‖2Pb‖² / c²; ‖x‖² ≤ level / λ_min
    gain_sq = lam_max * two_pb_sq / decay**2 / lam_min
    return {
        "lyapunov_ok": lyap == [[-x for x in row] for row in q0],
        "disc": disc, "lambda": (lam_min, lam_max), "norm_2Pb_sq": two_pb_sq,
        "level": lam_max * two_pb_sq / decay**2, "gain_sq": gain_sq,
        "gain_le_9": gain_sq <= 81, "triangle": 9 * Fraction(1, 24),
    }


def reproduce() -> list[tuple[str, bool, str]]:
    """The checks of Example 2.10: (what, passed, detail)."""
    ex = paper_argument_exact()
    out = [
        ("A^T P + P A = -Q0 for the paper's V", ex["lyapunov_ok"], ""),
        ("eigenvalues of P are 1 and 2 (exact)", ex["disc"] == 1 and ex["lambda"] == (1, 2),
         str(ex["lambda"])),
        ("invariant level 80 ||u||^2, ||x||^2 <= 80 ||u||^2 <= 81 ||u||^2",
         ex["level"] == 80 and ex["gain_le_9"], f"gain^2 = {ex['gain_sq']}"),
        ("9 * 1/24 = 3/8", ex["triangle"] == Fraction(3, 8), str(ex["triangle"])),
    ]
    tri = load_formation(EXAMPLES / "paper_triangle.toml")
    cert = certify(tri, "paper")
    gains = {e["gain_paper"] for e in cert.data["edges"].values()}
    out.append(("formopt paper method: gain 9 for kp = kd = 1", gains == {9.0}, str(gains)))
    radii = [cert.radius[i] for i in range(tri.n) if i != tri.leader_index]
    out.append(("formopt paper method: 3/8 m on the triangle",
                all(abs(r - 0.375) <= 1e-12 for r in radii), str(radii)))
    exact = certify(tri, "exact")
    r = max(exact.radius)
    out.append(("formopt exact: about 0.0579 m on the triangle", abs(r - 0.0579) < 5e-5,
                f"{r:.6f} (witness {max(exact.lower_bound):.6f})"))
    return out


def comparison_rows(files=FILES) -> list[dict]:
    """Largest radius over robots per method, each example in both modes."""
    rows = []
    for name in files:
        base = load_formation(EXAMPLES / name)
        for mode in ("follow", "broadcast"):
            f: Formation = replace(base, mode=mode)
            row = {"formation": name.removesuffix(".toml"), "mode": mode,
                   "file_mode": mode == base.mode}
            for m in METHODS:
                row[m] = max(certify(f, m).radius)
            row["witness"] = max(certify(f, "exact").lower_bound)
            rows.append(row)
    return rows


def markdown_table(rows: list[dict]) -> str:
    """The rows as a Markdown table (radii in m)."""
    head = "| formation | mode | paper | lemma | ellipsoid | exact | exact witness |"
    lines = [head, "|---|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        mode = r["mode"] + ("" if r["file_mode"] else " *")
        lines.append(f"| {r['formation']} | {mode} | {r['paper']:.4g} | {r['lemma']:.4g} | "
                     f"{r['ellipsoid']:.4g} | {r['exact']:.4g} | {r['witness']:.4g} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Print the reproduction checks and the comparison table."""
    ok = True
    for what, passed, detail in reproduce():
        ok &= passed
        print(f"[{'ok' if passed else 'FAIL'}] {what} {detail}")
    print()
    print(markdown_table(comparison_rows()))
    print("\n(* = mode switched from the example file's own mode)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
