"""Action matching (paper section 5): key-pose detection, the library Markov model, Viterbi.

- :mod:`~workbench.matching.keypose`: the scissor detector of equation 10.
- :mod:`~workbench.matching.markov`: transitions (equation 11) in banded + top-k form and
  emissions with the key-pose boost (equations 12-13).
- :mod:`~workbench.matching.viterbi`: the structured O(S k)-per-frame Viterbi, a dense
  numpy reference, path scoring and smoothing, and :func:`match_sequence` (the four
  methods side by side).

The decoder itself is ``workbench.matching.viterbi.viterbi``; it is not re-exported here, so
that ``workbench.matching.viterbi`` stays the module.
"""

from workbench.matching.keypose import Hit, detect_keyposes, keypose_score, scissor_hits, side_distances, smooth
from workbench.matching.markov import (
                                       MarkovModel,
                                       build_markov_model,
                                       dense_log_transitions,
                                       library_kld,
                                       log_emission,
                                       markov_model_from_kld,
)
from workbench.matching.viterbi import (
                                       METHODS,
                                       Match,
                                       match_sequence,
                                       path_log_prob,
                                       shape_only_path,
                                       smooth_path,
                                       viterbi_dense,
)

__all__ = [
    "Hit", "detect_keyposes", "keypose_score", "scissor_hits", "side_distances", "smooth",
    "MarkovModel", "build_markov_model", "markov_model_from_kld", "dense_log_transitions", "library_kld",
    "log_emission",
    "viterbi_dense", "path_log_prob", "shape_only_path", "smooth_path",
    "METHODS", "Match", "match_sequence",
]
