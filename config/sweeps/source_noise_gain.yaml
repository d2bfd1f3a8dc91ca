# Gaussian source (Fig. 3 scenario, 20 s): noise x gain a1 (the noiseless vehicle stops where
# F = a0 - a1 S = 0: on the source for a1 = 1, 0.87 m from it for 1.1, 1.34 m for 1.25; with
# a1 = 0.8 it drives past).  Per point: the fraction of paths
# within 1 m of the source at the end and ever, the first-passage time to that radius, and
# each moment closure's time in band (summary.json).
#   braitenberg sweep config/sweeps/source_noise_gain.yaml --out out/source
description: source seeking over noise x gain (success, time to the source)
scenario:
  stimulus: {type: gaussian, amplitude: 1.0, center: [0.0, 0.0], length: 2.0}
  connection: {type: linear, a0: 1.0, a1: 1.0}
  noise: {type: additive, sigma0: 0.1}
  vehicle: {wheelbase: 0.5, sensor_separation: 0.5}
  initial_pose: [-3.0, -1.0, 1.5708]
  step: 0.01
  duration: 20.0
  seed: 3
model: sde
paths: 10000
seed: 2
radius: 1.0
grid:
  noise.sigma0: [0.05, 0.1, 0.2, 0.4]
  connection.a1: [0.8, 1.0, 1.1, 1.25]
