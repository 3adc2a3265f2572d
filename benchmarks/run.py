"""The benchmarks, as ``vsqp-link bench --json`` runs them (they live in
``src/vsqp_link/bench/``, installed with the package): ``python benchmarks/run.py [--only
loop|hil]`` prints the figures as JSON."""

import json
import sys

from vsqp_link.bench import run_all

if __name__ == "__main__":
    only = sys.argv[sys.argv.index("--only") + 1] if "--only" in sys.argv else None
    print(json.dumps(run_all(progress=False, only=only), indent=2))
