# Gradient-variance diagnostics: `python -m pg_modules.app.diagnostics env=cartpole [diagnostics.checkpoint=<run>]`.
# The whole train config (conf/config.yaml) is composed first, so env=, network=, head=, algo=
# and seed= overrides mean what they mean for train.py; the diagnostics block comes on top.
defaults:
  - config
  - _self_

diagnostics:
  checkpoint: null          # a train.py run folder (or its checkpoint.pt): the partly trained snapshot, diagnosed beside the fresh one; null: the fresh policy only
  fresh: true               # with a checkpoint: diagnose the fresh policy (initialised from `seed`) too
  batches: 100              # independent batches per choice: the variance is taken over their gradients (>= 2)
  episodes_per_batch: 10    # whole episodes per batch; a batch gradient is sum_t grad log pi(a_t|s_t) * w_t / episodes
  reference_episodes: 2000  # episodes of the reference gradient (undiscounted reward-to-go: unbiased for grad E[sum_t r_t])
  reference_chunks: 20      # the reference is computed in this many chunks, whose spread gives its standard error (>= 2)
  gamma: null               # discount of the discounted choices (rtg, baselines, TD(0), n-step, GAE); null: algo.gamma
  lambdas: [0.9, 0.95, 0.99] # GAE lambdas, each in [0, 1]
  nstep: 5                  # n of the n-step advantage (A2C's batch length)
  critic: fit               # the V(s) of the critic-based choices: fit (regressed on discounted Monte-Carlo returns of separate episodes, per snapshot) | checkpoint (the checkpoint's own V critic; the fresh snapshot still fits one)
  critic_episodes: 200      # critic=fit: episodes of the regression data (a fifth held out for the reported R^2)
  critic_steps: 500         # critic=fit: Adam steps (full batch, or random minibatches of 4096 steps of larger data)
  critic_lr: 0.003          # critic=fit: Adam learning rate
  num_envs: 32              # parallel envs collecting the episodes (null: env.num_envs)
  out: null                 # output folder of the table, CSV and plot; null: the Hydra run folder

hydra:
  job:
    name: diagnostics       # as train.py's runs name theirs: the run folder's diagnostics.log
  run:
    dir: outputs/diagnostics/${now:%Y-%m-%d}/${now:%H-%M-%S}_${hydra:runtime.choices.env}
  sweep:
    dir: multirun/diagnostics/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}_${hydra.job.override_dirname}
