# Issue 20 layout 4: a quadrotor linearised at hover (12 states [p (3), v (3), roll/pitch/yaw (3), body rates (3)],
# 4 inputs [thrust, roll, pitch, yaw torques] about hover; m = 1 kg, g = 9.81, J = 0.1 I), a spherical denied area and
# target off the origin, a box W.
problem: denied_area
dynamics:
  A: [[0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0],
      [0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0],
      [0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0],
      [0, 0, 0, 0, 0, 0, 0, 9.81, 0, 0, 0, 0],
      [0, 0, 0, 0, 0, 0, -9.81, 0, 0, 0, 0, 0],
      [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0],
      [0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 0, 0],
      [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 0],
      [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1],
      [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0],
      [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0],
      [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]]
  B: [[0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0], [1, 0, 0, 0],
      [0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0], [0, 10, 0, 0], [0, 0, 10, 0], [0, 0, 0, 10]]
  Ts: 0.1
position: [0, 1, 2]
weights:
  Q: 1
  R: 1
areas:
  area: {radius: 3, center: [1.0, 0.5, 2.0]}
  target: {radius: 1, center: [1.0, 0.5, 2.0]}
x0: [8, 0.5, 2, 0, 0, 0, 0, 0, 0, 0, 0, 0]
perturbation:
  box: 0.01
controller:
  type: robust_mpc
  Ns_max: 25
  inner_steps: 5
simulation:
  trials: 3
  seed: 0
  sampler: uniform
