# Constant gradient (Fig. 4a): the stationary heading law across kappa = d delta g / (a1 sigma0^2)
# from 25.5 down to 0.40 (sigma0 from 0.07 to 0.56).  Eq. (17), sigma_thth = 1/kappa, is the
# small-noise limit: it holds at large kappa; at small kappa only the exact von Mises law
# (wrapped variance) describes the stationary heading.
#   braitenberg sweep config/sweeps/gradient_kappa.yaml --out out/kappa
description: heading law across kappa (eq. 17 vs the exact von Mises law)
scenario: ../fig4a_gradient_up.yaml
model: sde
paths: 20000
seed: 1
grid:
  noise.sigma0: [0.07, 0.1, 0.14, 0.2, 0.28, 0.4, 0.56]
