"""GNN heuristics of GHS and MOGHS: design features, the DiffPool network, V(d) and V(d, w).

Typical use::

    from moghs.grammar import load_grammar
    from moghs.heuristic import FeatureEncoder, UniversalHeuristic
    encoder = FeatureEncoder(load_grammar())          # F = 41 for terrestrial
    V = UniversalHeuristic(encoder, num_objectives=2)  # input F + 2, output 2
    V.scores(children, w)                              # w · V(child, w), one per child
"""

from .features import NUM_BASE_FEATURES, FeatureEncoder, pad_batch
from .network import Block, GraphHeuristic, num_clusters
from .universal import ScalarHeuristic, UniversalHeuristic

__all__ = ["NUM_BASE_FEATURES", "FeatureEncoder", "pad_batch", "Block", "GraphHeuristic",
           "num_clusters", "ScalarHeuristic", "UniversalHeuristic"]
