# TorchRL's CSVLogger only: <run>/logs/scalars/{train,eval}/*.csv (every backend writes these)
name: csv
