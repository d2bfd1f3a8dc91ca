# Paper Fig. 4b: as Fig. 4a but started heading *down* the gradient (theta = pi,
# the unstable heading; the printed eqs. (15)-(16) have this stability backwards).
# The noise tips each path off the unstable heading and the ensemble turns round
# to the stable, up-gradient heading: by the exact circular-moment transient, mean
# cos(theta) goes from -1 through 0 to 0.958 at t = 20 s (stationary: I1/I0 = 0.959).
/**:
  ros__parameters:
    stimulus: {type: linear, gradient: [0.5, 0.0], offset: 0.0}
    connection: {type: linear, a0: 1.0, a1: 1.0}
    noise: {type: additive, sigma0: 0.1}
    vehicle: {wheelbase: 0.5, sensor_separation: 0.5}
    initial_pose: [0.0, 0.0, 3.14159265358979]
    step: 0.01
    duration: 20.0
    seed: 12
