"""One module per ``imurig`` subcommand, each with ``register(subparsers)``.

A command module imports only the standard library at the top, so ``imurig --help`` stays
fast; the work it does imports the heavy modules inside its ``run``.
"""
