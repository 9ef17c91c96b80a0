"""Models: activations, networks, plants and closed loops in neuron form."""
from nnsos.models import enclosures, smooth  # noqa: F401  (register the true functions and the *_delta enclosures)
