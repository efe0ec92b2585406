"""Update-for-update parity with the reference implementations, written here in plain torch.

Each test builds our trainer from its recipe, collects real batches with its TorchRL collector,
and hands the same batches, weights and minibatch (or replay-sample) order to an independent
copy of the reference's update: CleanRL's ``ppo_atari.py`` (PPO), Stable-Baselines3's ``A2C``
and CleanRL's ``ddpg_continuous_action.py`` (DDPG). After the iterations both must hold the
same weights (float32, rtol 1e-5, atol 1e-6: weights near zero; they move by ~1e-3). A negative control per test shows that the comparison can
fail: the reference with one coefficient changed ends elsewhere.
"""

from __future__ import annotations

import copy
import tempfile

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from tensordict.nn import set_skip_existing
from torch import nn
from torch.distributions import Categorical

from pg_modules.app.trainers.off_policy import OffPolicyTrainer
from pg_modules.app.trainers.on_policy import OnPolicyTrainer
from tests.helpers import compose_cfg

CPU = ("precision=float32", "device=cpu", "threads=1", "logger.progress_bar=false")


def _ours(trainer) -> list[torch.Tensor]:
    """Our trained parameters in the loss's order (a shared trunk once)."""
    return [p.detach().clone() for _, p in trainer.loss.named_parameters()]


def _load(reference: list[nn.Parameter], ours: list[torch.Tensor]) -> None:
    assert [tuple(p.shape) for p in reference] == [tuple(p.shape) for p in ours]
    with torch.no_grad():
        for mine, theirs in zip(reference, ours, strict=True):
            mine.copy_(theirs)


def _assert_same(reference, ours, initial) -> None:
    moved = max(float((a - b).abs().max()) for a, b in zip(ours, initial, strict=True))
    assert moved > 1e-4, "the updates did not move the weights: nothing was compared"
    for mine, theirs in zip(reference, ours, strict=True):
        torch.testing.assert_close(theirs, mine.detach(), rtol=1e-5, atol=1e-6)


def clip_grad_norm_exact_(parameters, max_norm: float) -> torch.Tensor:
    """``nn.utils.clip_grad_norm_``'s rule (scale by ``max_norm / (norm + 1e-6)`` where that is
    below 1) with the norm summed in float64: float32 norms of the Nature CNN's 1.7M gradient
    entries differ by ~2e-5 between summation orders (torch's per-tensor norms, one flat
    reduction), which is more than the comparison allows."""
    grads = [p.grad for p in parameters if p.grad is not None]
    norm = torch.cat([g.double().flatten() for g in grads]).norm()
    coefficient = (max_norm / (norm + 1e-6)).clamp(max=1.0).float()
    for g in grads:
        g.mul_(coefficient)
    return norm


def _differs(reference, ours) -> bool:
    return any(not torch.allclose(a.detach(), b, rtol=1e-5, atol=1e-6) for a, b in zip(reference, ours, strict=True))


# ---------------------------------------------------------------------------------------- PPO
class CleanRLAtariAgent(nn.Module):
    """CleanRL's ppo_atari Agent: Nature CNN trunk, actor and critic heads (weights loaded from ours)."""

    def __init__(self, actions: int):
        super().__init__()
        self.network = nn.Sequential(
            nn.Conv2d(4, 32, 8, stride=4),
            nn.ReLU(),
            nn.Conv2d(32, 64, 4, stride=2),
            nn.ReLU(),
            nn.Conv2d(64, 64, 3, stride=1),
            nn.ReLU(),
            nn.Flatten(),
            nn.Linear(64 * 7 * 7, 512),
            nn.ReLU(),
        )
        self.actor = nn.Linear(512, actions)
        self.critic = nn.Linear(512, 1)

    def get_value(self, x):
        return self.critic(self.network(x / 255.0))

    def get_action_and_value(self, x, action):
        hidden = self.network(x / 255.0)
        probs = Categorical(logits=self.actor(hidden))
        return action, probs.log_prob(action), probs.entropy(), self.critic(hidden)


def cleanrl_ppo_iteration(agent, optimizer, batch, values, next_value, iteration, num_iterations, perms, args) -> None:
    """One iteration of CleanRL's ppo_atari.py loop after the rollout: lr annealing, GAE, then
    ``update_epochs`` passes over minibatches of ``perms`` (the indices into the flat batch).

    The rollout's stored arrays come from ``batch``: observations, actions, rewards, dones and
    the log-probabilities the collector sampled with (CleanRL's ``logprobs``), and ``values``
    ``[envs, time]`` and ``next_value`` ``[envs]``, the critic's ``V(s)`` under the same
    weights (CleanRL stores them during the rollout; ours computes them at the start of the
    update). They are handed over, not recomputed, because the clipped value loss amplifies
    float32 rounding of its centre (1e-7 in ``V(s)`` from another batch shape moves the weights
    by ~4e-6 over two iterations, when a reference fed ours ends within 2e-7)."""
    frac = 1.0 - (iteration - 1.0) / num_iterations
    optimizer.param_groups[0]["lr"] = frac * args["learning_rate"]
    # the rollout's arrays, [num_steps, num_envs] as CleanRL stores them (ours are [envs, time])
    obs = batch["observation"].transpose(0, 1).float()
    actions = batch["action"].transpose(0, 1)
    logprobs = batch["action_log_prob"].transpose(0, 1)
    values = values.transpose(0, 1)
    rewards = batch["next", "reward"].squeeze(-1).transpose(0, 1).sign()  # ClipRewardEnv
    next_dones = batch["next", "done"].squeeze(-1).transpose(0, 1).float()
    dones = torch.cat([batch["done"][:, :1].squeeze(-1).transpose(0, 1).float(), next_dones[:-1]])
    num_steps = rewards.shape[0]
    with torch.no_grad():
        next_value = next_value.reshape(1, -1)
        next_done = next_dones[-1]
        advantages = torch.zeros_like(rewards)
        lastgaelam = 0
        for t in reversed(range(num_steps)):
            if t == num_steps - 1:
                nextnonterminal = 1.0 - next_done
                nextvalues = next_value
            else:
                nextnonterminal = 1.0 - dones[t + 1]
                nextvalues = values[t + 1]
            delta = rewards[t] + args["gamma"] * nextvalues * nextnonterminal - values[t]
            advantages[t] = lastgaelam = delta + args["gamma"] * args["gae_lambda"] * nextnonterminal * lastgaelam
        returns = advantages + values

    # flattened in our buffer's order (env-major), so that the same indices pick the same frames
    def flat(x):
        return x.transpose(0, 1).reshape(-1, *x.shape[2:])

    b_obs, b_actions, b_logprobs = flat(obs), flat(actions), flat(logprobs)
    b_advantages, b_returns, b_values = flat(advantages), flat(returns), flat(values)
    batch_size = b_obs.shape[0]
    minibatch_size = batch_size // args["num_minibatches"]
    for epoch in range(args["update_epochs"]):
        b_inds = perms[epoch]
        for start in range(0, batch_size, minibatch_size):
            mb_inds = b_inds[start : start + minibatch_size]
            _, newlogprob, entropy, newvalue = agent.get_action_and_value(b_obs[mb_inds], b_actions.long()[mb_inds])
            logratio = newlogprob - b_logprobs[mb_inds]
            ratio = logratio.exp()
            mb_advantages = b_advantages[mb_inds]
            mb_advantages = (mb_advantages - mb_advantages.mean()) / (mb_advantages.std() + 1e-8)
            pg_loss1 = -mb_advantages * ratio
            pg_loss2 = -mb_advantages * torch.clamp(ratio, 1 - args["clip_coef"], 1 + args["clip_coef"])
            pg_loss = torch.max(pg_loss1, pg_loss2).mean()
            newvalue = newvalue.view(-1)
            v_loss_unclipped = (newvalue - b_returns[mb_inds]) ** 2
            v_clipped = b_values[mb_inds] + torch.clamp(newvalue - b_values[mb_inds], -args["clip_coef"], args["clip_coef"])
            v_loss_clipped = (v_clipped - b_returns[mb_inds]) ** 2
            v_loss = 0.5 * torch.max(v_loss_unclipped, v_loss_clipped).mean()
            loss = pg_loss - args["ent_coef"] * entropy.mean() + v_loss * args["vf_coef"]
            optimizer.zero_grad()
            loss.backward()
            clip_grad_norm_exact_(agent.parameters(), args["max_grad_norm"])  # CleanRL: nn.utils.clip_grad_norm_
            optimizer.step()


#: CleanRL's ppo_atari.py Args (update part); num_minibatches / epochs as in the test's batch
CLEANRL_PPO = dict(
    learning_rate=2.5e-4, gamma=0.99, gae_lambda=0.95, num_minibatches=4, update_epochs=4,
    clip_coef=0.1, ent_coef=0.01, vf_coef=0.5, max_grad_norm=0.5,
)  # fmt: skip


@pytest.mark.slow  # over 15 s (the default run stays under 6 minutes on 2 cores)
def test_ppo_iterations_end_on_cleanrl_ppo_atari_weights():
    # tuned/ppo_atari.yaml with CleanRL's batch (8 envs x 128 steps, 4 epochs of 4 minibatches
    # of 256) on Breakout (4 actions, 5 lives): episodic life ends training episodes inside the
    # batches, so the GAE's resets count; iterations 3 and 4 of ten, so the lr is annealed (0.8,
    # 0.7), Adam's state carries over, and the second batch comes from the updated policy
    envs, steps = 8, 128
    cfg = compose_cfg("algo=ppo", "env=atari", "env.game=Breakout", f"optim.anneal_frames={10 * envs * steps}", *CPU)
    assert (cfg.env.num_envs, cfg.collector.steps_per_env, cfg.algo.minibatch_size) == (envs, steps, envs * steps // 4)
    trainer = OnPolicyTrainer(cfg, tempfile.mkdtemp())
    agent = CleanRLAtariAgent(actions=int(trainer.env.action_spec.space.n))
    initial = _ours(trainer)
    _load(list(agent.parameters()), initial)
    optimizer = torch.optim.Adam(agent.parameters(), lr=CLEANRL_PPO["learning_rate"], eps=1e-5)
    control = copy.deepcopy(agent)  # the value term as this recipe had it before: 2x CleanRL's
    control_optimizer = torch.optim.Adam(control.parameters(), lr=CLEANRL_PPO["learning_rate"], eps=1e-5)
    batches = iter(trainer.collector)
    ends = 0
    try:
        for iteration in (3, 4):
            batch = next(batches).clone()
            assert not batch["next", "truncated"].any()  # CleanRL's dones would not bootstrap one
            assert batch["next", "reward"].abs().sum() > 0, "no reward in the batch"
            ends += int(batch["next", "done"].sum())
            # V(s) of the rollout (the collector's, which the update's estimator keeps) and of
            # its last next state, as the update's value estimator sees them
            assert trainer.rollout_values
            with torch.no_grad(), set_skip_existing(True):
                estimated = trainer.loss.value_estimator(batch.copy())
            values = estimated["state_value"].squeeze(-1)
            next_value = estimated["next", "state_value"][:, -1].squeeze(-1)
            torch.manual_seed(iteration)
            trainer._update(batch.clone(), frames_before_batch=(iteration - 1) * envs * steps)
            with torch.no_grad():  # the same V(s) as CleanRL's agent gives, up to float32 rounding
                torch.testing.assert_close(values, agent.get_value(batch["observation"].flatten(0, 1).float()).view(envs, steps))
                torch.testing.assert_close(next_value, agent.get_value(batch["next", "observation"][:, -1].float()).view(-1))
            # the minibatch order our buffer drew: TorchRL's SamplerWithoutReplacement, one
            # torch.randperm of the batch per epoch from the global generator
            torch.manual_seed(iteration)
            perms = [torch.randperm(envs * steps) for _ in range(CLEANRL_PPO["update_epochs"])]
            rollout = (batch, values, next_value, iteration, 10, perms)
            cleanrl_ppo_iteration(agent, optimizer, *rollout, CLEANRL_PPO)
            cleanrl_ppo_iteration(control, control_optimizer, *rollout, {**CLEANRL_PPO, "vf_coef": 1.0})
    finally:
        trainer.collector.shutdown()
    assert ends >= 2, "no episode ended in the batches: the GAE's resets were not compared"
    ours = _ours(trainer)
    _assert_same(list(agent.parameters()), ours, initial)
    assert _differs(list(control.parameters()), ours)


# ---------------------------------------------------------------------------------------- A2C
def sb3_mlp(sizes, out_features) -> nn.Sequential:
    """SB3's MlpPolicy branch (64-64 tanh) and its output layer."""
    layers: list[nn.Module] = []
    for fan_in, fan_out in zip(sizes[:-1], sizes[1:], strict=True):
        layers += [nn.Linear(fan_in, fan_out), nn.Tanh()]
    return nn.Sequential(*layers, nn.Linear(sizes[-1], out_features))


def sb3_a2c_update(pi, vf, optimizer, batch, args) -> None:
    """SB3's A2C: the rollout buffer's GAE (``compute_returns_and_advantage``) then ``train()``:
    one gradient step on the whole rollout."""
    # the rollout's arrays, [n_steps, n_envs] as SB3's RolloutBuffer stores them
    obs = batch["observation"].transpose(0, 1)
    actions = batch["action"].transpose(0, 1)
    rewards = batch["next", "reward"].squeeze(-1).transpose(0, 1)
    next_dones = batch["next", "done"].squeeze(-1).transpose(0, 1).float()
    episode_starts = torch.cat([batch["done"][:, :1].squeeze(-1).transpose(0, 1).float(), next_dones[:-1]])
    n_steps = rewards.shape[0]
    with torch.no_grad():
        values = vf(obs).squeeze(-1)
        last_values = vf(batch["next", "observation"][:, -1]).squeeze(-1)
        advantages = torch.zeros_like(rewards)
        last_gae_lam = 0
        for step in reversed(range(n_steps)):
            if step == n_steps - 1:
                next_non_terminal = 1.0 - next_dones[-1]
                next_values = last_values
            else:
                next_non_terminal = 1.0 - episode_starts[step + 1]
                next_values = values[step + 1]
            delta = rewards[step] + args["gamma"] * next_values * next_non_terminal - values[step]
            last_gae_lam = delta + args["gamma"] * args["gae_lambda"] * next_non_terminal * last_gae_lam
            advantages[step] = last_gae_lam
        returns = advantages + values
    distribution = Categorical(logits=pi(obs.flatten(0, 1)))
    log_prob = distribution.log_prob(actions.flatten(0, 1))
    entropy = distribution.entropy()
    new_values = vf(obs.flatten(0, 1)).flatten()
    policy_loss = -(advantages.flatten() * log_prob).mean()
    value_loss = F.mse_loss(returns.flatten(), new_values)
    entropy_loss = -torch.mean(entropy)
    loss = policy_loss + args["ent_coef"] * entropy_loss + args["vf_coef"] * value_loss
    optimizer.zero_grad()
    loss.backward()
    clip_grad_norm_exact_([*pi.parameters(), *vf.parameters()], args["max_grad_norm"])  # SB3: th.nn.utils.clip_grad_norm_
    optimizer.step()


#: SB3's A2C defaults (update part): RMSprop(alpha 0.99, eps 1e-5, weight_decay 0)
SB3_A2C = dict(learning_rate=7e-4, gamma=0.99, gae_lambda=1.0, ent_coef=0.0, vf_coef=0.5, max_grad_norm=0.5, rms_prop_eps=1e-5)


@pytest.mark.parametrize("ent_coef", [0.0, 0.01])  # SB3's default; rl-zoo's Atari entry's
def test_a2c_updates_end_on_sb3_a2c_weights(ent_coef):
    # tuned/a2c_cartpole.yaml: SB3's defaults, 8 envs x 5 steps
    cfg = compose_cfg("algo=a2c", "env=cartpole", f"algo.entropy_coeff={ent_coef}", *CPU)
    args = {**SB3_A2C, "ent_coef": ent_coef}
    trainer = OnPolicyTrainer(cfg, tempfile.mkdtemp())
    pi, vf = sb3_mlp([4, 64, 64], 2), sb3_mlp([4, 64, 64], 1)
    initial = _ours(trainer)
    _load([*pi.parameters(), *vf.parameters()], initial)

    def rmsprop(modules):
        params = [p for m in modules for p in m.parameters()]
        return torch.optim.RMSprop(params, lr=SB3_A2C["learning_rate"], alpha=0.99, eps=SB3_A2C["rms_prop_eps"], weight_decay=0)

    optimizer = rmsprop([pi, vf])
    control_pi, control_vf = copy.deepcopy(pi), copy.deepcopy(vf)
    control_optimizer = rmsprop([control_pi, control_vf])
    batches = iter(trainer.collector)
    ends = 0
    try:
        for _ in range(20):  # CartPole's early episodes end every ~20 steps: resets inside batches
            batch = next(batches).clone()
            assert not batch["next", "truncated"].any()
            ends += int(batch["next", "done"].sum())
            trainer._update(batch.clone(), frames_before_batch=0)
            sb3_a2c_update(pi, vf, optimizer, batch, args)
            sb3_a2c_update(control_pi, control_vf, control_optimizer, batch, {**args, "vf_coef": 0.25})
    finally:
        trainer.collector.shutdown()
    assert ends >= 5
    ours = _ours(trainer)
    _assert_same([*pi.parameters(), *vf.parameters()], ours, initial)
    assert _differs([*control_pi.parameters(), *control_vf.parameters()], ours)


# --------------------------------------------------------------------------------------- DDPG
class CleanRLQNetwork(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int):
        super().__init__()
        self.fc1 = nn.Linear(obs_dim + act_dim, 256)
        self.fc2 = nn.Linear(256, 256)
        self.fc3 = nn.Linear(256, 1)

    def forward(self, x, a):
        x = torch.cat([x, a], 1)
        return self.fc3(F.relu(self.fc2(F.relu(self.fc1(x)))))


class CleanRLActor(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, low, high):
        super().__init__()
        self.fc1 = nn.Linear(obs_dim, 256)
        self.fc2 = nn.Linear(256, 256)
        self.fc_mu = nn.Linear(256, act_dim)
        self.register_buffer("action_scale", torch.as_tensor((high - low) / 2.0, dtype=torch.float32))
        self.register_buffer("action_bias", torch.as_tensor((high + low) / 2.0, dtype=torch.float32))

    def forward(self, x):
        x = torch.tanh(self.fc_mu(F.relu(self.fc2(F.relu(self.fc1(x))))))
        return x * self.action_scale + self.action_bias


def cleanrl_ddpg_update(nets, optimizers, data, global_step, args) -> None:
    """The training block of CleanRL's ddpg_continuous_action.py for one sampled batch."""
    actor, qf1, target_actor, qf1_target = nets
    q_optimizer, actor_optimizer = optimizers
    with torch.no_grad():
        next_state_actions = target_actor(data["next_observations"])
        qf1_next_target = qf1_target(data["next_observations"], next_state_actions)
        next_q_value = data["rewards"].flatten() + (1 - data["dones"].flatten()) * args["gamma"] * qf1_next_target.view(-1)
    qf1_a_values = qf1(data["observations"], data["actions"]).view(-1)
    qf1_loss = F.mse_loss(qf1_a_values, next_q_value)
    q_optimizer.zero_grad()
    qf1_loss.backward()
    q_optimizer.step()
    if global_step % args["policy_frequency"] == 0:
        actor_loss = -qf1(data["observations"], actor(data["observations"])).mean()
        actor_optimizer.zero_grad()
        actor_loss.backward()
        actor_optimizer.step()
        for param, target_param in zip(actor.parameters(), target_actor.parameters(), strict=True):
            target_param.data.copy_(args["tau"] * param.data + (1 - args["tau"]) * target_param.data)
        for param, target_param in zip(qf1.parameters(), qf1_target.parameters(), strict=True):
            target_param.data.copy_(args["tau"] * param.data + (1 - args["tau"]) * target_param.data)


#: CleanRL's ddpg_continuous_action.py Args (update part)
CLEANRL_DDPG = dict(learning_rate=3e-4, gamma=0.99, tau=0.005, batch_size=32, policy_frequency=2)


@pytest.mark.parametrize("policy_frequency", [2, 1])  # CleanRL's (algo=ddpg's default); SB3's DDPG (tuned/ddpg_pendulum)
def test_ddpg_updates_end_on_cleanrl_ddpg_weights(policy_frequency):
    # InvertedPendulum-v5 (action bounds +-3: the tanh rescaling counts) under algo=ddpg's
    # defaults, CleanRL's; a short random start and small batches for a quick test. CleanRL's
    # loop with policy_frequency 1 is SB3's DDPG update (its TD3 with policy_delay 1).
    start, updates = 64, 40
    cfg = compose_cfg(
        "algo=ddpg", "env=inverted_pendulum", f"algo.init_random_frames={start}", f"algo.learning_starts={start}",
        f"algo.batch_size={CLEANRL_DDPG['batch_size']}", f"algo.policy_frequency={policy_frequency}", *CPU,
    )  # fmt: skip
    args = {**CLEANRL_DDPG, "policy_frequency": policy_frequency}
    trainer = OffPolicyTrainer(cfg, tempfile.mkdtemp())
    spec = trainer.env.action_spec
    low, high = spec.space.low.flatten().numpy(), spec.space.high.flatten().numpy()
    actor, qf1 = CleanRLActor(4, 1, low, high), CleanRLQNetwork(4, 1)
    initial = _ours(trainer)
    _load([*actor.parameters(), *qf1.parameters()], initial)
    target_actor, qf1_target = copy.deepcopy(actor), copy.deepcopy(qf1)
    nets = (actor, qf1, target_actor, qf1_target)
    optimizers = (torch.optim.Adam(qf1.parameters(), lr=3e-4), torch.optim.Adam(actor.parameters(), lr=3e-4))
    control = [copy.deepcopy(n) for n in nets]
    control_optimizers = (torch.optim.Adam(control[1].parameters(), lr=3e-4), torch.optim.Adam(control[0].parameters(), lr=3e-4))
    rows: dict[str, list[torch.Tensor]] = {k: [] for k in ("observations", "next_observations", "actions", "rewards", "dones")}
    terminations = 0
    batches = iter(trainer.collector)
    frames = 0
    try:
        while trainer.updates < updates:
            batch = next(batches).clone()
            for key, ours_key in (
                ("observations", "observation"),
                ("next_observations", ("next", "observation")),
                ("actions", "action"),
                ("rewards", ("next", "reward")),
                ("dones", ("next", "terminated")),
            ):
                rows[key].append(batch[ours_key].reshape(-1, *batch[ours_key].shape[2:]).float())
            terminations += int(batch["next", "terminated"].sum())
            before = trainer.updates
            seed = int(np.random.SeedSequence(frames).generate_state(1)[0])
            torch.manual_seed(seed)
            trainer._update(batch.clone(), frames_before_batch=frames)
            frames += batch.numel()
            # the replay samples our buffer drew: TorchRL's RandomSampler, one torch.randint
            # over the stored transitions per update, from the global generator
            torch.manual_seed(seed)
            stored = {key: torch.cat(value) for key, value in rows.items()}
            for update in range(before + 1, trainer.updates + 1):
                idx = torch.randint(0, len(stored["rewards"]), (CLEANRL_DDPG["batch_size"],))
                data = {key: value[idx] for key, value in stored.items()}
                cleanrl_ddpg_update(nets, optimizers, data, update, args)
                cleanrl_ddpg_update(control, control_optimizers, data, update, {**args, "policy_frequency": 3 - policy_frequency})
    finally:
        trainer.collector.shutdown()
    assert terminations >= 2, "no transition ended an episode: the (1 - done) bootstrap was not compared"
    ours = _ours(trainer)
    _assert_same([*actor.parameters(), *qf1.parameters()], ours, initial)
    assert _differs([*control[0].parameters(), *control[1].parameters()], ours)
    loss = trainer.loss
    our_targets = []  # the target copy of each trained parameter (TanhBounds' loc and scale are buffers)
    for name, _ in loss.named_parameters():
        network, *key = name.split(".")
        our_targets.append(getattr(loss, f"target_{network}").get(tuple(key)))
    reference_targets = [*target_actor.parameters(), *qf1_target.parameters()]
    _assert_same(reference_targets, [p.detach() for p in our_targets], [p.detach() for p in initial])
