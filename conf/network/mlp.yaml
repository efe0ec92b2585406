name: mlp
hidden: [64, 64]
activation: tanh          # tanh | relu | elu
init: default             # default (PyTorch's) | orthogonal (SB3's ortho_init, CleanRL's layer_init: gain sqrt 2 on the hidden layers, 0.01 on a policy's output, 1 on a value's)
shared_trunk: false        # one trunk for actor and critic (separate heads); the losses' separate_losses keeps the critic's gradient out of it
