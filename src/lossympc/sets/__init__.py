"""Set engine: polytopes, zonotopes, implicit sums, and certified invariant sets.

``from lossympc.sets import Polytope, mrpi`` is the public entry point; the modules below
hold the pieces (``polytope``, ``zonotope``, ``support`` for sets; ``invariant`` for mRPI,
GRPI, E, ERPI and X_f; ``template``/``adaptive``/``policy``/``directions`` for the
template fixed point behind them; ``lp`` for the LPs).
"""

from .invariant import (
    InvariantSet,
    as_zonotope,
    erpi,
    error_bound,
    grpi,
    max_positively_invariant,
    mrpi,
)
from .lp import LPError
from .polytope import EmptySetError, Polytope, UnboundedSetError
from .support import LinearSum, minkowski_power_sum, support
from .template import Certificate, NoInvariantSetError, default_directions, merge_directions
from .zonotope import Zonotope

__all__ = [
    "Certificate",
    "EmptySetError",
    "InvariantSet",
    "LPError",
    "LinearSum",
    "NoInvariantSetError",
    "Polytope",
    "UnboundedSetError",
    "Zonotope",
    "as_zonotope",
    "default_directions",
    "erpi",
    "error_bound",
    "grpi",
    "max_positively_invariant",
    "merge_directions",
    "minkowski_power_sum",
    "mrpi",
    "support",
]
