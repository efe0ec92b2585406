name: atari_cnn
hidden: 256
shared_trunk: false        # one trunk for actor and critic (separate heads); the losses' separate_losses keeps the critic's gradient out of it
