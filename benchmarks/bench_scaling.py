"""Benchmark report 'scaling' (same as `furao bench scaling`); see docs/benchmarks.md."""

import sys

from furao.bench import main

if __name__ == "__main__":
    sys.exit(main("scaling"))
