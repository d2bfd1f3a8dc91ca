# Paper Fig. 3: mean and covariance of the ensemble over time against the moment
# equations (13)-(14), corrected.  The paper uses 15 000 paths:
#   braitenberg simulate config/fig3_moments.yaml --paths 15000 --out out/fig3
/**:
  ros__parameters:
    stimulus: {type: gaussian, amplitude: 1.0, center: [0.0, 0.0], length: 2.0}
    connection: {type: linear, a0: 1.0, a1: 1.0}
    noise: {type: additive, sigma0: 0.1}
    vehicle: {wheelbase: 0.5, sensor_separation: 0.5}
    initial_pose: [-3.0, -1.0, 1.5708]
    step: 0.01
    duration: 10.0
    seed: 3
