name: bernoulli           # one sigmoid choosing between two actions (Pong UP/DOWN)
