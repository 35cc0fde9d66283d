"""Benchmark report 'height' (same as `furao bench height`); see docs/benchmarks.md."""

import sys

from furao.bench import main

if __name__ == "__main__":
    sys.exit(main("height"))
