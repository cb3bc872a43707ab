# Issue 20 layout 3: a 3-D double integrator (n = 6) with off-centre ellipsoids of their own shapes and a
# polytope W (the box [-0.05, 0.05]^6 cut by two planes: not a box, not symmetric per axis).
problem: denied_area
dynamics:
  preset: double_integrator
  dim: 3
  Ts: 0.1
weights:
  Q: 1
  R: 1
areas:
  area: {shape: [1, 1.2, 0.8], radius: 4, center: [0.5, 0, -0.5]}
  target: {shape: [1.5, 1, 1], radius: 1.5, center: [1.0, 0.3, -0.2]}
x0: [8, 0, 1, 1, -3, 0]
perturbation:
  G: [[1, 0, 0, 0, 0, 0], [-1, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0], [0, -1, 0, 0, 0, 0],
      [0, 0, 1, 0, 0, 0], [0, 0, -1, 0, 0, 0], [0, 0, 0, 1, 0, 0], [0, 0, 0, -1, 0, 0],
      [0, 0, 0, 0, 1, 0], [0, 0, 0, 0, -1, 0], [0, 0, 0, 0, 0, 1], [0, 0, 0, 0, 0, -1],
      [1, 1, 1, 0, 0, 0], [0, 0, 0, -1, -1, -1]]
  g: [0.05, 0.05, 0.05, 0.05, 0.05, 0.05, 0.05, 0.05, 0.05, 0.05, 0.05, 0.05, 0.1, 0.1]
controller:
  type: robust_mpc
  Ns_max: 20
  inner_steps: 5
simulation:
  trials: 3
  seed: 0
  sampler: uniform
