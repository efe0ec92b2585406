name: categorical         # softmax over the env's discrete actions
