name: tanh_normal         # tanh-squashed Gaussian within the action bounds
