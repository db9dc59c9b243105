"""moghs: multi-objective co-design of robots on RoboGrammar's graph grammar.

Layers, each importable alone, with one-way dependencies:
``grammar`` -> ``robot`` -> ``sim`` -> ``control`` -> ``tasks`` -> ``heuristic``
-> ``search`` -> ``experiments`` -> ``cli``.
"""

__version__ = "0.1.0"
