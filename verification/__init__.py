"""Independent evidence for formopt's guarantees (re-checks, falsification, reproductions).

Run the scripts as modules from the repository root, e.g.
``python -m verification.example_2_10``. Their core functions are also exercised by
the unit tests on small cases.
"""
