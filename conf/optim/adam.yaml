name: adam                # adam | rmsprop | sgd
lr: 0.01
eps: 1.0e-08
max_grad_norm: null       # gradient clipping by global norm; null: off
anneal_lr: false          # decay the learning rate linearly to 0 over total_frames
