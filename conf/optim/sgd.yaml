name: sgd                 # plain stochastic gradient descent (the lecture notes' updates)
lr: 0.001
max_grad_norm: null       # gradient clipping by global norm; null: off
anneal_lr: false          # decay the learning rate linearly to 0 over total_frames
