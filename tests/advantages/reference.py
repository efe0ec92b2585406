"""Plain-numpy reference implementations, one trajectory row at a time (no vectorisation)."""

import numpy as np


def mc_return_row(reward, done, terminated, gamma, *, next_value=None, reward_to_go=True, reset_on_reward=False):
    """Monte-Carlo return of one [T] row: segments end at done, at non-zero rewards
    (reset_on_reward) and at the row's end; truncated ends bootstrap from next_value."""
    reward = np.asarray(reward, dtype=np.float64)
    T = len(reward)
    out = np.zeros(T)
    start = 0
    for t in range(T):
        point = reset_on_reward and reward[t] != 0
        if not (done[t] or point or t == T - 1):
            continue
        running = 0.0
        if next_value is not None and not terminated[t] and not point:
            running = next_value[t]
        for k in range(t, start - 1, -1):
            running = reward[k] + gamma * running
            out[k] = running
        if not reward_to_go:
            out[start : t + 1] = out[start]
        start = t + 1
    return out


def karpathy_discount_rewards(r, gamma):
    """pg-pong.py's discount_rewards, verbatim."""
    discounted_r = np.zeros_like(r)
    running_add = 0
    for t in reversed(range(0, r.size)):
        if r[t] != 0:
            running_add = 0  # reset the sum, since this was a game boundary (pong specific!)
        running_add = running_add * gamma + r[t]
        discounted_r[t] = running_add
    return discounted_r


def random_batch(shape, *, p_done=0.1, p_truncated=0.05, p_reward=1.0, seed=0):
    """Random rewards and episode ends: ``shape`` is [*B, T]; returns arrays [*B, T]."""
    rng = np.random.default_rng(seed)
    reward = rng.normal(size=shape) * (rng.random(shape) < p_reward)
    terminated = rng.random(shape) < p_done
    truncated = (rng.random(shape) < p_truncated) & ~terminated
    done = terminated | truncated
    next_value = rng.normal(size=shape)
    return reward, done, terminated, next_value


def nstep_return_row(reward, done, terminated, next_value, gamma, n):
    """n-step return of one [T] row: ``sum_{k<n} gamma^k r_{t+k} + gamma^n V(s_{t+n})``,
    stopped at the first episode end (a termination adds nothing, a truncation or the
    row's last step adds ``gamma^(k+1) V(s')`` of that step)."""
    T = len(reward)
    out = np.zeros(T)
    for t in range(T):
        total, discount = 0.0, 1.0
        for i in range(t, min(t + n, T)):
            total += discount * reward[i]
            discount *= gamma
            if terminated[i]:
                break
            if done[i] or i == T - 1 or i == t + n - 1:
                total += discount * next_value[i]
                break
        out[t] = total
    return out


def gae_row(reward, done, terminated, value, next_value, gamma, lmbda):
    """GAE of one [T] row, straight from the definition ``A_t = sum_k (gamma lmbda)^k delta_{t+k}``
    inside the step's trajectory (ended by ``done`` or the row's end)."""
    T = len(reward)
    delta = np.asarray(reward, dtype=np.float64) + gamma * (1 - np.asarray(terminated, dtype=np.float64)) * next_value - value
    out = np.zeros(T)
    for t in range(T):
        weight = 1.0
        for i in range(t, T):
            out[t] += weight * delta[i]
            if done[i]:
                break
            weight *= gamma * lmbda
    return out
