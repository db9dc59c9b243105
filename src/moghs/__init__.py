"""moghs: multi-objective co-design of robots on RoboGrammar's graph grammar.

Layers, each importable alone, with one-way dependencies:
``grammar`` -> ``robot`` -> ``sim`` -> ``control`` -> ``tasks`` -> ``heuristic``
-> ``search`` -> ``experiments`` -> ``cli``.
"""

import os as _os

__version__ = "0.1.0"

# With torch's default busy-waiting OpenMP threads a learning step slows down
# some 40x whenever another process (an evaluation worker, say) holds a core;
# passive waiting avoids that. Set here because it only works before torch loads.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
