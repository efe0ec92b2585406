# @package _global_
# Optuna (hydra-optuna-sweeper, TPE) over PPO's learning rate and entropy coefficient; each
# trial's objective is its final evaluation (the reward train.py returns), maximised:
#     python train.py -m +experiment=ppo_optuna [env=... hydra.sweeper.n_trials=...]
# A failed trial (bad value, non-finite loss) returns NaN and is recorded as failed; the study
# goes on. The study's best value and parameters: <sweep dir>/optimization_results.yaml.
defaults:
  - override /algo: ppo
  - override /hydra/sweeper: optuna
  - override /hydra/sweeper/sampler: tpe
hydra:
  sweeper:
    direction: maximize
    study_name: ppo_lr_entropy
    n_trials: 20
    n_jobs: 1                # trials per batch; with hydra/launcher=joblib they run side by side
    max_failure_rate: 1.0    # failed trials never stop the study
    sampler:
      seed: 0
    params:
      optim.lr: tag(log, interval(0.0001, 0.01))
      algo.entropy_coeff: interval(0.0, 0.05)
