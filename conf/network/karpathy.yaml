# Karpathy's pg-pong policy net: 6400 -> 200 (ReLU) -> out
name: karpathy
hidden: 200
shared_trunk: false        # one trunk for actor and critic (separate heads); the losses' separate_losses keeps the critic's gradient out of it
