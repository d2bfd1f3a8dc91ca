# Paper Fig. 2b: as Fig. 2a, but with state-dependent noise that vanishes at the
# source: sigma(s) = sigma0 max(0, 1 - s/s_zero) with s_zero = the source amplitude.
/**:
  ros__parameters:
    stimulus: {type: gaussian, amplitude: 1.0, center: [0.0, 0.0], length: 2.0}
    connection: {type: linear, a0: 1.0, a1: 1.0}
    noise: {type: vanishing, sigma0: 0.2, s_zero: 1.0}
    vehicle: {wheelbase: 0.5, sensor_separation: 0.5}
    initial_pose: [-3.0, -1.0, 1.5708]
    step: 0.01
    duration: 10.0
    seed: 7
