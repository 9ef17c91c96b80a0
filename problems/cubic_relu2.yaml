# A size-guard case (issue 14): a 2-state loop, two ReLU neurons, a cubic plant, the default quartic V.
# With x+ cubic, V(x+) has degree 12: the global program has ten 126x126 multiplier blocks and a 209x209
# remainder (about 104,000 SDP variables, some 67 GB for Clarabel by nnsos.sos.size's model). global, local,
# local-sdp-only and reduced refuse it before building: exit 1, not_certified, with the size and the settings
# that would shrink it. Algorithm 1 (quadratic V by default) fits and certifies a region.
name: cubic_relu2
description: two ReLU neurons on a cubic plant; too large for the default quartic V (size guard)
states: [x1, x2]
plant:
  type: explicit
  dynamics: ["0.5*x1 + 0.1*x2^3 + u", "0.5*x2 - 0.1*x1^3"]
controller:
  layers:
    - W: [[0.3, -0.2], [-0.1, 0.4]]
      b: [0.0, 0.0]
      activation: relu
    - W: [[-0.2, 0.1]]
      b: [0.0]
      activation: identity
analysis:
  method: global
  region: ["1 - x1^2 - x2^2"]
  box: [[-1, 1], [-1, 1]]
