name: atari_cnn
hidden: 256
