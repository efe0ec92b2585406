"""Karpathy's 2016 ``pg-pong.py`` ("Pong from Pixels"), re-implemented in numpy: the 2016 baseline.

A faithful port of the 130-line script of the blog post
(https://karpathy.github.io/2016/05/31/rl/, gist a4166c7fe253700972fcbc77e4ea32c5) to
gymnasium 1.x / ale-py, numpy only (no torch), one environment, one process:

* ``prepro``: crop rows 35:195, downsample by 2 (red channel), erase the background
  (144, 109), binarise -> 80x80 = 6400 inputs; the input is the difference of two
  consecutive preprocessed frames (zeros at the first frame of an episode);
* policy 6400-200-1: ReLU hidden layer, sigmoid output = P(UP), weights
  ``randn / sqrt(fan_in)``, no biases; action UP (2) or DOWN (3) drawn from it;
* returns discounted with gamma 0.99, the running sum reset at every nonzero reward
  (a point ends: Pong-specific), standardised per episode; gradient of
  ``log p(action) * return`` summed over the steps of an episode and over a batch of
  10 episodes, then one RMSProp ascent step (lr 1e-4, decay 0.99, eps 1e-5);
* ``running_reward = 0.99 * running_reward + 0.01 * episode_reward``.

The env is ``gymnasium.make("ALE/Pong-v5")``: frameskip 4 and sticky actions 0.25 (the
2016 script used ``gym.make("Pong-v0")``: frameskip 2-4 at random, sticky 0.25), the
same env semantics as ``train.py env=pong``. The seed drives the initial weights, the
action draws (one ``numpy.random.RandomState``) and the env's first reset.

It is the 2016 side of ``benchmarks/reinforce_pong_vs_2016.sh`` (running reward against
wall time next to ``train.py algo=reinforce env=pong``). ``--out`` is started afresh
(header line), then one row is appended per episode and flushed at once (a killed run
keeps its log)::

    wall_seconds,episodes,agent_steps,episode_reward,running_reward

Run it on one core for 25 minutes::

    OMP_NUM_THREADS=1 taskset -c 0 python benchmarks/karpathy_pg_pong.py --minutes 25 \\
        --out benchmarks/runs/karpathy_2016/log.csv
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

# hyperparameters of the 2016 script
H = 200  # hidden units
BATCH_SIZE = 10  # episodes per parameter update
LEARNING_RATE = 1e-4
GAMMA = 0.99  # discount factor
DECAY_RATE = 0.99  # RMSProp decay of the leaky sum of grad^2
RMSPROP_EPS = 1e-5
D = 80 * 80  # input dimensionality: 80x80 grid
UP, DOWN = 2, 3  # ALE Pong actions (RIGHT = up, LEFT = down)

COLUMNS = ("wall_seconds", "episodes", "agent_steps", "episode_reward", "running_reward")

# prepro's pixel map as a lookup table: 0 (black), 144 and 109 (background) -> 0, else 1
_LUT = np.ones(256, dtype=np.float64)
_LUT[[0, 144, 109]] = 0.0


def prepro(frame: np.ndarray) -> np.ndarray:
    """210x160x3 uint8 frame -> 6400 float vector (crop, downsample by 2, erase background, binarise).

    Same output as the 2016 code (which edits the frame in place)::

        I = I[35:195]; I = I[::2, ::2, 0]; I[I == 144] = 0; I[I == 109] = 0; I[I != 0] = 1
    """
    return _LUT[frame[35:195:2, ::2, 0]].ravel()


def discount_rewards(r: np.ndarray, gamma: float = GAMMA) -> np.ndarray:
    """Discounted returns of one episode, the running sum reset at each point scored (Pong-specific)."""
    discounted = np.zeros_like(r)
    running_add = 0.0
    for t in reversed(range(r.size)):
        if r[t] != 0:
            running_add = 0.0  # a game boundary
        running_add = running_add * gamma + r[t]
        discounted[t] = running_add
    return discounted


def sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x))


def init_model(rng: np.random.RandomState) -> dict[str, np.ndarray]:
    return {
        "W1": rng.randn(H, D) / np.sqrt(D),  # "Xavier" initialisation
        "W2": rng.randn(H) / np.sqrt(H),
    }


def policy_forward(model: dict[str, np.ndarray], x: np.ndarray) -> tuple[float, np.ndarray]:
    """P(UP) and the hidden state."""
    h = model["W1"] @ x
    h[h < 0] = 0  # ReLU
    logp = model["W2"] @ h
    return sigmoid(logp), h


def policy_backward(model: dict[str, np.ndarray], epx: np.ndarray, eph: np.ndarray, epdlogp: np.ndarray) -> dict:
    """Gradient of sum_t epdlogp[t] * logit[t] through the net (eph: hidden states, epx: inputs)."""
    dW2 = (eph.T @ epdlogp).ravel()
    dh = np.outer(epdlogp, model["W2"])
    dh[eph <= 0] = 0  # backprop through ReLU
    dW1 = dh.T @ epx
    return {"W1": dW1, "W2": dW2}


def make_env(seed: int):
    import ale_py
    import gymnasium

    gymnasium.register_envs(ale_py)
    env = gymnasium.make("ALE/Pong-v5")  # frameskip 4, repeat_action_probability 0.25
    env.action_space.seed(seed)
    return env


def train(minutes: float, seed: int, out: Path, max_episodes: int | None = None, quiet: bool = False) -> dict:
    """Train for ``minutes`` of wall time (or ``max_episodes``); appends one row per episode to ``out``."""
    rng = np.random.RandomState(seed)
    model = init_model(rng)
    grad_buffer = {k: np.zeros_like(v) for k, v in model.items()}
    rmsprop_cache = {k: np.zeros_like(v) for k, v in model.items()}
    env = make_env(seed)

    out.parent.mkdir(parents=True, exist_ok=True)
    log = open(out, "w", buffering=1)  # a fresh log: one run per file
    log.write(",".join(COLUMNS) + "\n")
    log.flush()

    budget = minutes * 60.0
    start = time.perf_counter()
    observation, _ = env.reset(seed=seed)
    prev_x = None
    xs, hs, dlogps, drs = [], [], [], []
    running_reward = None
    reward_sum = 0.0
    episode_number = 0
    agent_steps = 0
    try:
        while True:
            cur_x = prepro(observation)
            x = cur_x - prev_x if prev_x is not None else np.zeros(D)
            prev_x = cur_x

            aprob, h = policy_forward(model, x)
            action = UP if rng.uniform() < aprob else DOWN

            xs.append(x)
            hs.append(h)
            y = 1 if action == UP else 0  # "fake label"
            dlogps.append(y - aprob)  # d log p(action) / d logit

            observation, reward, terminated, truncated, _ = env.step(action)
            agent_steps += 1
            reward_sum += reward
            drs.append(reward)

            if terminated or truncated:
                episode_number += 1
                epx = np.vstack(xs)
                eph = np.vstack(hs)
                epdlogp = np.vstack(dlogps)
                epr = np.vstack(drs)
                xs, hs, dlogps, drs = [], [], [], []

                discounted_epr = discount_rewards(epr)
                discounted_epr -= np.mean(discounted_epr)
                discounted_epr /= np.std(discounted_epr)

                epdlogp *= discounted_epr  # modulate the gradient with the advantage
                grad = policy_backward(model, epx, eph, epdlogp)
                for k in model:
                    grad_buffer[k] += grad[k]

                if episode_number % BATCH_SIZE == 0:  # RMSProp ascent step every batch
                    for k, v in model.items():
                        g = grad_buffer[k]
                        rmsprop_cache[k] = DECAY_RATE * rmsprop_cache[k] + (1 - DECAY_RATE) * g**2
                        model[k] += LEARNING_RATE * g / (np.sqrt(rmsprop_cache[k]) + RMSPROP_EPS)
                        grad_buffer[k] = np.zeros_like(v)

                running_reward = reward_sum if running_reward is None else running_reward * 0.99 + reward_sum * 0.01
                wall = time.perf_counter() - start
                log.write(f"{wall:.3f},{episode_number},{agent_steps},{reward_sum:g},{running_reward:.6f}\n")
                log.flush()
                if not quiet:
                    print(
                        f"episode {episode_number}: reward {reward_sum:+.0f}, running reward {running_reward:.3f}, "
                        f"{agent_steps} agent steps, {agent_steps / wall:.0f} steps/s, {wall / 60:.1f} min",
                        flush=True,
                    )
                reward_sum = 0.0
                observation, _ = env.reset()
                prev_x = None
                if wall >= budget or (max_episodes is not None and episode_number >= max_episodes):
                    break
    finally:
        log.close()
        env.close()
    wall = time.perf_counter() - start
    return {
        "episodes": episode_number,
        "agent_steps": agent_steps,
        "wall_seconds": wall,
        "steps_per_second": agent_steps / wall if wall > 0 else float("nan"),
        "running_reward": running_reward,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--minutes", type=float, default=25.0, help="wall-clock budget (checked at episode ends)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("benchmarks/runs/karpathy_2016/log.csv"), help="CSV log (overwritten)")
    parser.add_argument("--max-episodes", type=int, default=None, help="stop after this many episodes too")
    parser.add_argument("--quiet", action="store_true", help="no line per episode")
    args = parser.parse_args(argv)
    try:  # the machine line (it imports torch, only here: the training is numpy only)
        from pg_modules.modules.precision import machine_line
    except ImportError:  # run from a checkout without the package installed
        sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
        from pg_modules.modules.precision import machine_line
    print(machine_line(), flush=True)
    result = train(args.minutes, args.seed, args.out, args.max_episodes, args.quiet)
    print(
        f"done: {result['episodes']} episodes, {result['agent_steps']} agent steps in {result['wall_seconds']:.0f} s "
        f"({result['steps_per_second']:.0f} agent steps/s), running reward {result['running_reward']}; log {args.out}",
        file=sys.stderr,
    )


if __name__ == "__main__":
    main()
