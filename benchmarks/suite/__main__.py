"""``python -m benchmarks.suite`` (see :mod:`benchmarks.suite`)."""

from .cli import main

main()
