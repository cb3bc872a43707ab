# Issue 20 layout 2: a drag vehicle with the velocity first (state [vx, vy, px, py], position: [2, 3])
# and an off-centre denied area and target.
problem: denied_area
dynamics:
  A: [[-0.2, 0, 0, 0], [0, -0.2, 0, 0], [1, 0, 0, 0], [0, 1, 0, 0]]
  B: [[1, 0], [0, 1], [0, 0], [0, 0]]
  Ts: 0.1
position: [2, 3]
weights:
  Q: 1
  R: 1
areas:
  area: {radius: 4, center: [1.0, -0.5]}
  target: {radius: 1.5, center: [1.5, -0.5]}
x0: [2, -5, 11, -0.5]
perturbation:
  box: 0.1
controller:
  type: robust_mpc
  Ns_max: 30
  inner_steps: 5
simulation:
  trials: 3
  seed: 0
  sampler: uniform
