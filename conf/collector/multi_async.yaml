# TorchRL's MultiAsyncCollector: `workers` processes as multi_sync, each batch from whichever
# worker finished first while the others go on collecting (data up to one update old)
defaults:
  - single
  - _self_
kind: multi_async
workers: 2
