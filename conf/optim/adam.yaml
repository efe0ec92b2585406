name: adam                # adam | rmsprop | sgd
lr: 0.01
eps: 1.0e-08
max_grad_norm: null       # gradient clipping by global norm; null: off
anneal_lr: false          # decay the learning rate linearly to 0 over anneal_frames
anneal_frames: null       # the frames at which an annealed rate reaches 0; null: total_frames
