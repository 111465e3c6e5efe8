"""Method-specific re-checks behind :meth:`Certificate.check` (floating point).

The independent, exact-arithmetic re-checks live in ``verification/certify_recheck.py``.
"""

from __future__ import annotations

import numpy as np

from formopt.exceptions import CertificationError

__all__ = ["check_data"]


def _fail(cert, what: str) -> None:
    raise CertificationError(f"certificate ({cert.method}): {what}")


def check_data(cert) -> None:
    """Dispatch to the re-check of ``cert.method``; raise CertificationError on failure."""
    leader_rows = [i for i, r in enumerate(cert.radius) if r == 0.0]
    if not leader_rows:
        _fail(cert, "no robot has radius 0 (the leader's)")
    fn = globals().get(f"_check_{cert.method}")
    if fn is not None:
        fn(cert)


def _check_exact(cert) -> None:
    data = cert.data
    if "l1_bounds" not in data:
        return
    K = data["channel_bounds"]
    rtol = data["rtol"]
    for name, per in data["l1_bounds"].items():
        i = cert.names.index(name)
        lo = sum(K[j] * v[0] for j, v in per.items())
        up = sum(K[j] * v[1] for j, v in per.items())
        if any(v[0] > v[1] for v in per.values()):
            _fail(cert, f"robot {name!r}: an L1 lower bound exceeds its upper bound")
        if not np.isclose(up, cert.radius[i], rtol=1e-12, atol=0):
            _fail(cert, f"robot {name!r}: radius {cert.radius[i]} != sum K_j U_ij = {up}")
        if not np.isclose(lo, cert.lower_bound[i], rtol=1e-12, atol=0):
            _fail(cert, f"robot {name!r}: lower bound != sum K_j L_ij")
        if up - lo > rtol * lo + 1e-300:
            _fail(cert, f"robot {name!r}: gap {up - lo:.3g} exceeds rtol {rtol}")
