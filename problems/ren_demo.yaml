name: ren_demo
states: [x1, x2]
plant:
  dynamics: ["x1 + 0.1*x2", "0.9*x2 + 0.1*u"]
controller:
  type: ren
  matrices:
    A: [[0.5]]
    B1: [[0.1, 0.0]]
    B2: [[0.1, 0.0]]
    C1: [[0.2], [0.0]]
    D11: [[0.0, 0.0], [0.3, 0.0]]
    D12: [[-1.0, -0.5], [0.0, -1.0]]
    C2: [[0.0]]
    D21: [[0.5, 0.5]]
    D22: [[-0.5, -1.0]]
  activations: [tanh_approx, relu]
analysis:
  method: global
  lyapunov_degree: 2
  box: [[-2, 2], [-2, 2], [-2, 2]]
