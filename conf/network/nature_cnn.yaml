# The Nature-DQN CNN (Mnih et al. 2015) on 4x84x84 uint8 frame stacks (env=atari), x/255 inside:
# conv 32x8x8/4 - conv 64x4x4/2 - conv 64x3x3/1 - 512 (ReLU) -> out; orthogonal init (gain sqrt 2,
# policy head 0.01, value head 1), as CleanRL's and SB3's Atari A2C/PPO
name: nature_cnn
hidden: 512
shared_trunk: true         # one trunk for actor and critic (separate heads), the usual Atari A2C/PPO net; the losses' separate_losses keeps the critic's gradient out of it
