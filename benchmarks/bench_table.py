"""Benchmark report 'table' (same as `furao bench table`); see docs/benchmarks.md."""

import sys

from furao.bench import main

if __name__ == "__main__":
    sys.exit(main("table"))
