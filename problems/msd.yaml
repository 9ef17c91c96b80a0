# The paper's implicit mass-spring-damper (section "Implicit Mass-Spring-Damper System") as a problem file.
# m q'' = -k q - d2 lambda_tanh(d1 q') + u, backward Euler with Ts = 0.05,
# u(x) = lambda_sp(K_hat x + 1) - lambda_sp(K_hat x - 1) - 1, K_hat = 2 sqrt(c_sp + 1/4) K, K = -[0.0714, 0.742].
name: msd_yaml
description: implicit mass-spring-damper from a problem file
states: [q, qdot]
plant:
  type: backward_euler
  ts: 0.05
  A: [[0.0, 1.0], [-0.5, 0.0]]          # [[0, 1], [-k/m, 0]]
  B: [[0.0], [1.0]]                     # [0, 1/m]
  nonlinearities:
    - activation: {name: tanh_approx, c_tanh: 1.0}
      input: [0.0, 0.1]                 # d1 * qdot+
      gain: [0.0, -0.5]                 # -d2/m
controller:
  layers:
    - W: [[-0.12204622, -1.26832351], [-0.12204622, -1.26832351]]
      b: [1.0, -1.0]
      activation: {name: softplus_approx, c_sp: 0.480453013918201}
    - W: [[1.0, -1.0]]
      b: [-1.0]
      activation: identity
analysis:
  method: global
  lyapunov_degree: 4
  box: [[-6, 6], [-6, 6]]
