"""The benchmarks, each run as a script from the checkout (they import each other by file name,
as scripts of one folder do):

    python scripts/benchmarks/speed.py      # speed and memory of `ins-gnss run`, 1 h and 10 h logs
    python scripts/benchmarks/fixes.py      # what a fix costs: 1-20 Hz, aircraft, streaming
    python scripts/benchmarks/smoother.py   # `run --smooth` against the forward run

speed.py --fixes and speed.py --smooth forward to the other two. Results: docs/performance.md.
"""
