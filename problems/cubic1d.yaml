# x+ = 0.5 x + x^3 (issue 14): a cubic plant whose degrees the multipliers must follow. The origin is LAS with
# region of attraction |x| < 1/sqrt(2) = 0.7071 (the other fixed points are x = +-1/sqrt(2)). V(x+) has degree
# 6, so Algorithm 1's m_V and m_Q are quartic (a quadratic m_V cannot match the top term -v x^6 of -V(x+)).
# The plant has no input: the controller is one zero-weight linear layer.
name: cubic1d
description: x+ = 0.5 x + x^3, region of attraction (-0.7071, 0.7071)
states: [x]
plant:
  type: explicit
  dynamics: ["0.5*x + x^3 + u"]
controller:
  layers:
    - W: [[0.0]]
      b: [0.0]
      activation: identity
analysis:
  method: sequential
  box: [[-1, 1]]
