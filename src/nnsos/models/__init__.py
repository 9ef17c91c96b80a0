"""Models: activations, networks, plants and closed loops in neuron form."""
from nnsos.models import enclosures  # noqa: F401  (registers the enclosures of tanh, softplus, sigmoid, arctan)
