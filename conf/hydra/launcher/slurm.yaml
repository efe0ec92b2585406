# @package hydra.launcher
# A SLURM cluster through hydra-submitit-launcher: `hydra/launcher=slurm` is its submitit_slurm
# with this project's defaults (every key of submitit_slurm can still be set on the command line):
#     python train.py -m hydra/launcher=slurm hydra.launcher.partition=<yours> algo=a2c,ppo seed=0,1,2,3,4
# Each job is one task with `cpus_per_task` cores (SLURM confines it to them: the ALE's threads
# follow; set `threads=` for torch's), its log under <sweep dir>/.submitit/.
defaults:
  - submitit_slurm
  - _self_
timeout_min: 240          # per job; a job past it is killed (resume=<its run folder> continues it)
cpus_per_task: 2
gpus_per_node: 0          # device=auto uses a GPU where SLURM gives one
mem_gb: 8
nodes: 1
tasks_per_node: 1
partition: null           # your cluster's partition
array_parallelism: 64     # jobs of the sweep running at once
setup: []                 # shell lines run before each job, e.g. ["source ~/venv/bin/activate"]
