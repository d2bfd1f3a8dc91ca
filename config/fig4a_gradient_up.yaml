# Paper Fig. 4a (vehicle 3a; the caption's "3b" is a slip): constant gradient
# grad S = (0.5, 0) 1/m (psi = 0), linear F, additive noise, started heading up the
# gradient (the stable heading).  Heading: dphi = -k sin(phi) dt + sqrt(2D) dB with
# k = delta a1 g / d = 0.5 1/s and D = a1^2 sigma0^2 / d^2 = 0.04 1/s; stationary
# wrapped heading ~ von Mises(0, kappa = d delta g / (a1 sigma0^2) = 12.5);
# eq. (17): sigma_thth = 1/kappa = 0.08 rad^2, time constant d/(2 delta a1 g) = 1 s.
/**:
  ros__parameters:
    stimulus: {type: linear, gradient: [0.5, 0.0], offset: 0.0}
    connection: {type: linear, a0: 1.0, a1: 1.0}
    noise: {type: additive, sigma0: 0.1}
    vehicle: {wheelbase: 0.5, sensor_separation: 0.5}
    initial_pose: [0.0, 0.0, 0.0]
    step: 0.01
    duration: 10.0
    seed: 11
