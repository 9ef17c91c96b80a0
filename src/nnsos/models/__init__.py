"""Models: activations, networks, plants and closed loops in neuron form."""
from nnsos.models import enclosures, smooth, univariate  # noqa: F401  (register the true functions, *_delta)
