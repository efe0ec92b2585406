name: mlp
hidden: [64, 64]
activation: tanh          # tanh | relu | elu
shared_trunk: false        # one trunk for actor and critic (separate heads); the losses' separate_losses keeps the critic's gradient out of it
