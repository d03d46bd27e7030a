"""The scripts behind the figures in docs/ and the README, one folder per simulator (see README.md here).

Each script runs both as `python benchmarks/<sim>/<script>.py` and as `python -m benchmarks.<sim>.<script>`
from the repository root; the scripts import one another as `benchmarks.<sim>.<script>`.
"""

import os

RESULTS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")  # the recorded results
