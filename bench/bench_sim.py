"""Simulator benchmark: `python bench/bench_sim.py [--physics | --workload]` (same as `evorobogami bench`)."""

import sys

from evorobogami.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
