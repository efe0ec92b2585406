"""Evaluation of a policy: deterministic (the training runs' figure), or sampled.

Example:
    >>> from tensordict.nn import TensorDictModule
    >>> from torchrl.envs import GymEnv, RewardSum, TransformedEnv
    >>> env = TransformedEnv(GymEnv("CartPole-v1"), RewardSum())
    >>> policy = TensorDictModule(lambda obs: torch.tensor([1.0, 0.0]).expand(*obs.shape[:-1], 2),
    ...                           in_keys=["observation"], out_keys=["action"])
    >>> evaluate(env, policy, max_steps=5).shape
    torch.Size([1])
"""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule
from torchrl.envs import EnvBase, ExplorationType, set_exploration_type

__all__ = ["evaluate"]


@torch.no_grad()
def evaluate(
    env: EnvBase, policy: TensorDictModule, max_steps: int, exploration: ExplorationType = ExplorationType.DETERMINISTIC
) -> torch.Tensor:
    """Returns the policy's return of the first episode of every sub-env of ``env``.

    Sub-envs run in parallel until each has finished one episode (or ``max_steps``); an
    unfinished episode counts with the reward collected so far. Only the episode totals are kept,
    step by step, never the rollout.

    Args:
        env: the evaluation env; it must write ``("next", "episode_reward")`` (TorchRL's ``RewardSum``).
        policy: the policy.
        max_steps: the most steps per sub-env (at least 1).
        exploration: how the policy picks actions: ``DETERMINISTIC`` (the default: its mode, as
            the training runs evaluate), or ``RANDOM`` (sampled, as it collects).

    Returns:
        ``[sub-envs]`` returns, as floats.
    """
    returns = finished = None
    with set_exploration_type(exploration):
        tensordict = env.reset()
        for _ in range(max_steps):
            tensordict, next_tensordict = env.step_and_maybe_reset(policy(tensordict))
            done = tensordict.get(("next", "done")).reshape(-1)
            total = tensordict.get(("next", "episode_reward")).reshape(-1).float()
            if returns is None:
                returns, finished = total.clone(), torch.zeros_like(done)
            assert finished is not None  # set with returns
            returns = torch.where(finished, returns, total)  # frozen at each sub-env's first episode end
            finished = finished | done
            if bool(finished.all()):
                break
            tensordict = next_tensordict
    assert returns is not None  # max_steps >= 1 (the eval schema's minimum): at least one step
    return returns
