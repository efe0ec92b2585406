name: rmsprop
lr: 0.0001
alpha: 0.99               # Karpathy's decay rate
eps: 1.0e-05
max_grad_norm: null
anneal_lr: false          # decay the learning rate linearly to 0 over anneal_frames
anneal_frames: null       # the frames at which an annealed rate reaches 0; null: total_frames
