"""Benchmark report 'error' (same as `furao bench error`); see docs/benchmarks.md."""

import sys

from furao.bench import main

if __name__ == "__main__":
    sys.exit(main("error"))
