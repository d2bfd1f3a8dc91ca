# Paper Fig. 2a: noisy trajectories of vehicle 3a towards a Gaussian source,
# additive sensor noise (sigma(s) = sigma0).  Linear F(s) = a0 - a1 s stops the
# vehicle where S = a0/a1 = 1, i.e. at the source.
/**:
  ros__parameters:
    stimulus: {type: gaussian, amplitude: 1.0, center: [0.0, 0.0], length: 2.0}
    connection: {type: linear, a0: 1.0, a1: 1.0}
    noise: {type: additive, sigma0: 0.1}
    vehicle: {wheelbase: 0.5, sensor_separation: 0.5}
    initial_pose: [-3.0, -1.0, 1.5708]   # x [m], y [m], theta [rad]
    step: 0.01        # h [s]
    duration: 10.0    # [s] per episode
    seed: 7
