"""``python -m bench.fuzz [--seconds N] [--only TARGET ...] [--driver auto|atheris|fallback]``.

Fuzzes every decoder of untrusted input (:mod:`bench.fuzz.targets`) for a fixed budget per
target, one worker process at a time (:mod:`bench.fuzz.engine`); results in bench/out/fuzz.json,
reproducers under bench/out/fuzz/TARGET/. ``--reproduce FILE --only TARGET`` runs one input
through its target in this process and shows what escapes.
"""

import sys

from bench.fuzz import main

if __name__ == "__main__":
    main(sys.argv[1:])
