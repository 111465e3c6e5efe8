"""One module per CLI command; each exposes ``run(args) -> int``.

Commands only load inputs, call library functions and write outputs.
"""
