name: gaussian
sigma: learned            # fixed | learned (state-independent) | state_dependent
init_sigma: 1.0
clip: true                # keep actions inside the env's bounds (ClippedNormal: bound actions scored by the tail mass)
