name: gaussian
sigma: learned            # fixed | learned (state-independent) | state_dependent
init_sigma: 1.0
