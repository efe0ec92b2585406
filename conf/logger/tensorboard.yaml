# the CSV logs plus TorchRL's TensorboardLogger: event files in <run>/tensorboard/
# (each scalar at step = env frames; view with `tensorboard --logdir outputs`). Needs: pip install tensorboard
name: tensorboard
