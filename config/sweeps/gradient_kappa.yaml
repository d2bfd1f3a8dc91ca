# Constant gradient (Fig. 4a): the stationary heading law across kappa = d delta g / (a1 sigma0^2)
# from 25.5 down to 0.40 (sigma0 from 0.07 to 0.56).  Eq. (17), sigma_thth = 1/kappa, is the
# small-noise limit: it holds at large kappa; at small kappa only the exact von Mises law
# (wrapped variance) describes the stationary heading.  30 s per path: at kappa ~ 1 the
# heading relaxes at a rate ~ D = a1^2 sigma0^2 / d^2 (0.3 /s), not 1/(time constant), so the
# stationary window (the last third) starts after 20 s.
#   braitenberg sweep config/sweeps/gradient_kappa.yaml --out out/kappa
description: heading law across kappa (eq. 17 vs the exact von Mises law)
scenario: ../fig4a_gradient_up.yaml
fixed: {duration: 30.0}
model: sde
paths: 10000
seed: 1
record_every: 5
grid:
  noise.sigma0: [0.07, 0.1, 0.14, 0.2, 0.28, 0.4, 0.56]
