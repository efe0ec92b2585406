# Karpathy's pg-pong policy net: 6400 -> 200 (ReLU) -> out
name: karpathy
hidden: 200
