# Issue 20 layout 1: an off-centre elliptic target with its own shape, a discrete model (Ad, Bd as given).
# The thesis's double integrator sampled at Ts = 0.1 s by hand (the exact ZOH), Q^D = R^D = 0.1 I.
problem: denied_area
dynamics:
  Ad: [[1, 0, 0.1, 0], [0, 1, 0, 0.1], [0, 0, 1, 0], [0, 0, 0, 1]]
  Bd: [[0.005, 0], [0, 0.005], [0.1, 0], [0, 0.1]]
  Ts: 0.1
weights:
  Qd: 0.1
  Rd: 0.1
areas:
  area: {radius: 4}
  target: {shape: [[1, 0], [0, 2.25]], radius: 1.6, center: [1.0, 0.5]}
x0: [10, 0, 2, -5]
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
