# TorchRL's RayCollector (pip install "ray[default]"): `workers` collectors as Ray actors, one
# CPU each, on the nodes of a Ray cluster; batches as multi_async (from whichever actor is ready)
defaults:
  - single
  - _self_
kind: ray
workers: 2
ray_address: null       # a running cluster ("auto", or "ray://<head>:10001"); null: start a local Ray
