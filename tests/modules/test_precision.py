"""Mixed precision: timing and resolving ``precision``, the Autocast wrapper, the builders'
wrapping, and a bfloat16 A2C update against the float32 one. bfloat16 autocast runs on any CPU
(bf16 instructions only make it fast), so nothing here needs them; ``cpu_bf16_support`` is
monkeypatched to take each branch of ``auto``."""

import time

import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict
from torch import nn
from torchrl.data import Bounded, Categorical, Unbounded
from torchrl.envs import ExplorationType, set_exploration_type

from pg_modules.app.builders.modules import build_actor, build_actor_critic, build_critic
from pg_modules.app.config import ConfigError
from pg_modules.app.config.validation import validate
from pg_modules.modules import Autocast, autocast, is_autocast, resolve_precision
from pg_modules.modules import precision as precision_module
from pg_modules.modules.collection import CategoricalSampler, collection_policy, is_lean_categorical
from pg_modules.objectives import A2CLoss
from tests.helpers import compose_cfg

CPU = torch.device("cpu")
BF16 = torch.bfloat16


def mlp_cfg(hidden=(16,), shared_trunk=False):
    return OmegaConf.create({"name": "mlp", "hidden": list(hidden), "activation": "tanh", "shared_trunk": shared_trunk})


def nature_cfg(shared_trunk=True):
    return OmegaConf.create({"name": "nature_cnn", "hidden": 512, "shared_trunk": shared_trunk})


CATEGORICAL = OmegaConf.create({"name": "categorical"})
FRAMES = Bounded(0, 255, (4, 84, 84), dtype=torch.uint8)


def support(monkeypatch, kind: str) -> None:
    """Makes this CPU report ``kind`` bf16 support (``amx``, ``avx512_bf16`` or ``none``)."""
    monkeypatch.setattr(precision_module, "cpu_bf16_support", lambda: kind)


def mlp(hidden=64):
    return nn.Sequential(nn.Linear(4, hidden), nn.Tanh(), nn.Linear(hidden, hidden), nn.Tanh(), nn.Linear(hidden, 2))


# ----------------------------------------------------------------------------- time_precisions / resolve_precision
def test_time_precisions_times_both_and_leaves_the_network_as_it_was():
    net = mlp()
    before = [p.detach().clone() for p in net.parameters()]
    timings = precision_module.time_precisions(net, torch.randn(64, 4), min_seconds=0.01)
    assert set(timings) == {"float32", "bfloat16"}
    assert all(0 < t < 1 for t in timings.values())
    assert all(p.grad is None for p in net.parameters())
    assert all(torch.equal(p, b) for p, b in zip(net.parameters(), before, strict=True))
    assert not isinstance(net, Autocast) and all(not isinstance(m, Autocast) for m in net.modules())


def test_time_precisions_tells_a_slower_network_apart():
    """A network 16x wider takes longer in both precisions: the timings measure the work."""
    x = torch.randn(128, 4)
    small = precision_module.time_precisions(mlp(16), x, min_seconds=0.02)
    large = precision_module.time_precisions(mlp(512), x, min_seconds=0.02)
    assert large["float32"] > small["float32"] and large["bfloat16"] > small["bfloat16"]


@pytest.mark.parametrize(
    "timings, expected",
    [
        ({"float32": 2.0, "bfloat16": 1.0}, BF16),
        ({"float32": 1.1, "bfloat16": 1.0}, BF16),  # the margin itself
        ({"float32": 1.09, "bfloat16": 1.0}, torch.float32),  # a near tie is not worth the rounding
        ({"float32": 1.0, "bfloat16": 2.0}, torch.float32),
    ],
)
def test_fastest_precision_takes_bf16_from_the_margin(timings, expected):
    assert precision_module.AUTO_MARGIN == 1.1
    assert precision_module.fastest_precision(timings) == expected


def test_time_threads_times_each_count_and_restores_torchs():
    net = mlp()
    torch.set_num_threads(1)
    try:
        timings = precision_module.time_threads(net, torch.randn(64, 4), (1, 2), min_seconds=0.01)
        assert torch.get_num_threads() == 1, "the thread count the caller had"
    finally:
        torch.set_num_threads(1)
    assert set(timings) == {1, 2} and all(0 < t < 1 for t in timings.values())
    assert all(p.grad is None for p in net.parameters())


def test_time_calls_tells_a_slower_call_apart():
    small, large = torch.randn(32, 32), torch.randn(512, 512)
    timings = precision_module.time_calls(
        {"small": lambda: small @ small, "large": lambda: large @ large}, torch.device("cpu"), 0.01
    )
    assert timings["large"] > timings["small"] > 0


@pytest.mark.parametrize(
    "timings, expected",
    [
        ({1: 2.0, 2: 1.0}, 2),
        ({1: 1.25, 2: 1.0}, 2),  # the margin itself
        ({1: 1.2, 2: 1.0}, 1),  # a small gain: the second core is left to the envs
        ({1: 1.0, 2: 2.0}, 1),
        ({1: 3.0, 2: 1.0, 4: 0.9}, 2),  # more threads must beat the count already taken by the margin
        ({1: 3.0, 2: 1.0, 4: 0.5}, 4),
    ],
)
def test_fastest_threads_takes_more_threads_from_the_margin(timings, expected):
    assert precision_module.THREADS_MARGIN == 1.25
    assert precision_module.fastest_threads(timings) == expected


def test_time_calls_mean_counts_the_slow_calls():
    """A call that is slow one time in two: its fastest call hides it, its mean does not."""
    turns = iter(range(1000))

    def sometimes_slow():
        torch.ones(4).sum()
        if next(turns) % 2:
            time.sleep(0.01)

    fast = lambda: torch.ones(4).sum()  # noqa: E731
    fastest = precision_module.time_calls({"a": sometimes_slow, "b": fast}, torch.device("cpu"), 0.0)
    mean = precision_module.time_calls({"a": sometimes_slow, "b": fast}, torch.device("cpu"), 0.0, statistic="mean")
    assert fastest["a"] < 0.002 and mean["a"] > 0.002 > mean["b"]
    with pytest.raises(ValueError, match="statistic must be 'min' or 'mean'"):
        precision_module.time_calls({"b": fast}, torch.device("cpu"), 0.0, statistic="median")


@pytest.mark.parametrize("kind", ["amx", "avx512_bf16"])
@pytest.mark.parametrize("bf16_seconds, expected", [(2.0e-3, torch.float32), (0.5e-3, BF16)])
def test_auto_times_the_network_on_bf16_cpus(monkeypatch, kind, bf16_seconds, expected):
    """``auto`` times this network on this input in both precisions and takes the faster (which
    of the two is faster depends on the machine and its load, so the timings are given here;
    ``time_precisions`` itself is timed for real)."""
    support(monkeypatch, kind)
    assert precision_module.bf16_capable(CPU)
    net, x = mlp(), torch.randn(32, 4)
    timings = precision_module.time_precisions(net, x, min_seconds=0.01)
    assert set(timings) == {"float32", "bfloat16"} and all(seconds > 0 for seconds in timings.values())
    timed = []

    def given(network, example):
        timed.append((network, example))
        return {"float32": 1.0e-3, "bfloat16": bf16_seconds}

    monkeypatch.setattr(precision_module, "time_precisions", given)
    assert resolve_precision("auto", CPU, network=net, example=x) == expected
    assert timed == [(net, x)]
    with pytest.raises(ValueError, match=r"^precision = 'auto': times the network .*: pass network and example$"):
        resolve_precision("auto", CPU)


def test_auto_is_float32_without_bf16_instructions(monkeypatch):
    support(monkeypatch, "none")  # plain AVX2: bf16 is emulated, nothing to time
    assert not precision_module.bf16_capable(CPU)
    assert resolve_precision("auto", CPU) == torch.float32
    assert resolve_precision("auto", "meta") == torch.float32


@pytest.mark.parametrize("bf16", [True, False])
def test_auto_on_cuda_follows_its_bf16_support(monkeypatch, bf16):
    support(monkeypatch, "amx")  # the CPU's AMX says nothing about a GPU
    monkeypatch.setattr(precision_module, "cuda_has_bf16", lambda device: bf16)
    assert precision_module.bf16_capable(torch.device("cuda:0")) is bf16
    if not bf16:
        assert resolve_precision("auto", torch.device("cuda:0")) == torch.float32


@pytest.mark.parametrize("kind", ["amx", "avx512_bf16", "none"])
def test_explicit_precisions_ignore_the_hardware(monkeypatch, kind):
    support(monkeypatch, kind)
    assert resolve_precision("float32", CPU) == torch.float32
    assert resolve_precision("bfloat16", CPU) == BF16


@pytest.mark.parametrize("bad", ["fp16", "float16", "BF16", "", 16, None])
def test_bad_precision_names_the_field_and_the_choices(bad):
    with pytest.raises(ValueError, match=r"precision = .*must be one of auto, float32, bfloat16"):
        resolve_precision(bad, CPU)


def test_cpu_has_amx_reads_the_capabilities(monkeypatch):
    assert isinstance(precision_module.cpu_has_amx(), bool)
    monkeypatch.setattr(torch.cpu, "get_capabilities", lambda: {"amx_bf16": False, "amx_tile": False})
    assert precision_module.cpu_has_amx() is False
    monkeypatch.setattr(torch.cpu, "get_capabilities", lambda: {"amx_bf16": True, "amx_tile": True})
    monkeypatch.setattr(torch._C._cpu, "_init_amx", lambda: False)  # the kernel refused the tile state
    assert precision_module.cpu_has_amx() is False
    monkeypatch.delattr(torch.cpu, "get_capabilities")  # an older torch
    assert precision_module.cpu_has_amx() is False


@pytest.mark.parametrize(
    ("capabilities", "kernel_allows_amx", "expected"),
    [
        ({"amx_bf16": True, "amx_tile": True, "avx512_bf16": True}, True, "amx"),  # Sapphire Rapids
        ({"amx_bf16": True, "amx_tile": True, "avx512_bf16": True}, False, "avx512_bf16"),  # tiles refused
        ({"amx_bf16": False, "amx_tile": False, "avx512_bf16": True}, True, "avx512_bf16"),  # AMD Zen 4
        ({"amx_bf16": False, "amx_tile": False, "avx512_bf16": False}, True, "none"),  # AVX2 only
    ],
)
def test_cpu_bf16_support_tells_amx_avx512_bf16_and_neither(monkeypatch, capabilities, kernel_allows_amx, expected):
    monkeypatch.setattr(torch.cpu, "get_capabilities", lambda: capabilities)
    monkeypatch.setattr(torch._C._cpu, "_init_amx", lambda: kernel_allows_amx)
    assert precision_module.cpu_bf16_support() == expected
    line = precision_module.machine_line()
    assert precision_module.BF16_SUPPORT[expected] in line


def test_cpu_bf16_support_without_the_capability_api(monkeypatch):
    monkeypatch.delattr(torch.cpu, "get_capabilities")  # an older torch
    assert precision_module.cpu_bf16_support() == "none"


def test_machine_line_names_the_cpu_cores_and_threads(monkeypatch):
    import os

    model = next((line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name")), None)
    threads = torch.get_num_threads()
    line = precision_module.machine_line()
    assert line.startswith("machine: ")
    if model is not None:
        assert model in line
    assert f"{len(os.sched_getaffinity(0))} cores available" in line and f"torch threads: {threads}" in line
    assert precision_module.BF16_SUPPORT[precision_module.cpu_bf16_support()] in line


def test_cuda_has_bf16_is_false_off_cuda():
    assert precision_module.cuda_has_bf16(CPU) is False


# ----------------------------------------------------------------------------- config
def test_config_precision_default_and_choices():
    cfg = compose_cfg()
    assert cfg.precision == "auto"
    validate(cfg)
    for value in ("float32", "bfloat16"):
        validate(compose_cfg(f"precision={value}"))
    with pytest.raises(ConfigError, match=r"^precision = 'fp16': must be one of auto, float32, bfloat16$"):
        validate(compose_cfg("precision=fp16"))


# ----------------------------------------------------------------------------- Autocast
class Probe(nn.Module):
    """Records the dtype its linear layer computed in."""

    def __init__(self):
        super().__init__()
        self.linear = nn.Linear(4, 3)
        self.seen = None

    def forward(self, x):
        y = self.linear(x)
        self.seen = y.dtype
        return y, y.argmax(-1)


def test_autocast_computes_in_bf16_and_returns_float32():
    probe = Probe()
    net = Autocast(probe, BF16)
    y, index = net(torch.randn(5, 4))
    assert probe.seen == BF16
    assert y.dtype == torch.float32 and index.dtype == torch.int64
    assert probe.linear.weight.dtype == torch.float32  # autocast, not .to(bfloat16)
    assert not torch.is_autocast_enabled("cpu")  # nothing leaks out of the call


def test_autocast_gradients_reach_float32_parameters():
    torch.manual_seed(0)
    reference = nn.Sequential(nn.Linear(4, 16), nn.Tanh(), nn.Linear(16, 2))
    net = Autocast(reference, BF16)
    x = torch.randn(8, 4)
    net(x).pow(2).sum().backward()
    grads = [p.grad.clone() for p in reference.parameters()]
    assert all(g is not None and g.dtype == torch.float32 and g.abs().sum() > 0 for g in grads)
    reference.zero_grad()
    reference(x).pow(2).sum().backward()  # the float32 gradients, for scale
    for g16, p in zip(grads, reference.parameters(), strict=True):
        assert torch.allclose(g16, p.grad, rtol=0.05, atol=0.02 * p.grad.abs().max().item())


def test_autocast_follows_the_input_device_type():
    net = Autocast(nn.Linear(2, 2), BF16)  # device_type None: from the input at each call
    assert net.device_type is None and net(torch.zeros(1, 2)).dtype == torch.float32
    with pytest.raises(ValueError, match="low-precision"):
        Autocast(nn.Linear(2, 2), torch.float32)


def test_float32_builds_no_wrapper():
    layer = nn.Linear(2, 2)
    assert autocast(layer, None) is layer and autocast(layer, torch.float32) is layer
    assert not is_autocast(torch.float32) and is_autocast(BF16)
    actor = build_actor(mlp_cfg(), CATEGORICAL, Unbounded((4,)), Categorical(2), precision=torch.float32)
    assert not any(isinstance(m, Autocast) for m in actor.modules())


# ----------------------------------------------------------------------------- builders
def test_builders_wrap_the_networks():
    actor = build_actor(mlp_cfg(), CATEGORICAL, Unbounded((4,)), Categorical(2), precision=BF16)
    assert isinstance(actor.module[0].module, Autocast)
    critic = build_critic(mlp_cfg(), Unbounded((4,)), precision=BF16)
    assert isinstance(critic.module, Autocast)
    qsa = build_critic(mlp_cfg(), Unbounded((3,)), kind="state_action_value", action_spec=Bounded(-1, 1, (2,)), precision=BF16)
    td = TensorDict({"observation": torch.randn(5, 3), "action": torch.rand(5, 2)}, [5])
    assert qsa(td)["state_action_value"].dtype == torch.float32
    gaussian = build_actor(
        mlp_cfg(), OmegaConf.create({"name": "gaussian"}), Unbounded((3,)), Bounded(-1, 1, (2,)), precision=BF16
    )
    with set_exploration_type(ExplorationType.RANDOM):
        out = gaussian(TensorDict({"observation": torch.randn(5, 3)}, [5]))
    assert out["loc"].dtype == out["scale"].dtype == out["action_log_prob"].dtype == torch.float32


def test_shared_trunk_is_wrapped_heads_stay_float32():
    actor, critic = build_actor_critic(mlp_cfg(shared_trunk=True), CATEGORICAL, Unbounded((4,)), Categorical(3), precision=BF16)
    trunk = actor.module[0]
    assert trunk is critic.module[0] and isinstance(trunk.module, Autocast)
    assert not any(isinstance(m, Autocast) for head in (actor.module[1], critic.module[1]) for m in head.modules())
    td = critic(actor(TensorDict({"observation": torch.randn(6, 4)}, [6])))
    assert td["hidden"].dtype == td["logits"].dtype == td["state_value"].dtype == torch.float32


def test_collection_policy_runs_a_wrapped_net():
    """CategoricalSampler calls ``actor.module[0].module``, the Autocast wrapper: same logits and
    draws as the actor, log-probabilities up to float rounding."""
    actor = build_actor(nature_cfg(shared_trunk=False), CATEGORICAL, FRAMES, Categorical(6), precision=BF16)
    assert is_lean_categorical(actor) and isinstance(collection_policy(actor), CategoricalSampler)
    frames = torch.randint(0, 256, (3, 4, 84, 84), dtype=torch.uint8)
    outs = []
    for policy in (actor, CategoricalSampler(actor)):
        torch.manual_seed(1)
        with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
            outs.append(policy(TensorDict({"observation": frames}, [3])))
    assert outs[1]["logits"].dtype == torch.float32
    for key in ("logits", "action"):
        assert torch.equal(outs[0][key], outs[1][key])
    torch.testing.assert_close(outs[0]["action_log_prob"], outs[1]["action_log_prob"], rtol=0, atol=1e-6)


@pytest.mark.parametrize("precision", [torch.float32, BF16])
def test_collection_policy_runs_a_shared_trunk_then_the_head(precision):
    """An actor-critic's actor behind a shared trunk (the Nature CNN, as A2C and PPO build it on
    Atari): CategoricalSampler runs the trunk and the head, writes the trunk's output as the actor
    does, and draws the actor's actions; the losses' single-network fast path still declines it
    (their own shared-trunk path computes its log-probabilities)."""
    actor, critic = build_actor_critic(nature_cfg(shared_trunk=True), CATEGORICAL, FRAMES, Categorical(6), precision=precision)
    assert len(actor.module) == 3 and actor.module[0] is critic.module[0]
    assert is_lean_categorical(actor, shared_trunk=True) and not is_lean_categorical(actor)
    sampler = collection_policy(actor)
    assert isinstance(sampler, CategoricalSampler) and sampler.out_keys == actor.out_keys == [
        "hidden",
        "logits",
        "action",
        "action_log_prob",
    ]
    frames = torch.randint(0, 256, (5, 4, 84, 84), dtype=torch.uint8)
    for seed in range(5):
        outs = []
        for policy in (actor, sampler):
            torch.manual_seed(seed)
            with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
                outs.append(policy(TensorDict({"observation": frames}, [5])))
        assert set(outs[0].keys()) == set(outs[1].keys())
        for key in ("hidden", "logits", "action"):
            assert torch.equal(outs[0][key], outs[1][key]), key
        torch.testing.assert_close(outs[0]["action_log_prob"], outs[1]["action_log_prob"], rtol=0, atol=1e-5)


@pytest.mark.parametrize("precision", [torch.float32, BF16])
def test_collection_policy_with_the_critic_writes_its_values(precision):
    """Given the critic that shares the trunk, the collection policy also writes ``V(s)``: the
    critic's own value of each state, in random and deterministic exploration; a critic of its
    own (no shared trunk) adds nothing, and a head that is no plain module is refused."""
    from tensordict.nn import TensorDictModule

    actor, critic = build_actor_critic(nature_cfg(shared_trunk=True), CATEGORICAL, FRAMES, Categorical(6), precision=precision)
    policy = collection_policy(actor, critic)
    assert isinstance(policy, CategoricalSampler) and policy.out_keys == [*actor.out_keys, "state_value"]
    frames = torch.randint(0, 256, (5, 4, 84, 84), dtype=torch.uint8)
    with torch.no_grad():
        expected = critic(TensorDict({"observation": frames}, [5]))["state_value"]
        for exploration in (ExplorationType.RANDOM, ExplorationType.DETERMINISTIC):
            with set_exploration_type(exploration):
                got = policy(TensorDict({"observation": frames}, [5]))
            assert torch.equal(got["state_value"], expected), exploration
    # any other actor on a shared trunk: the actor, then the critic's head
    gaussian = OmegaConf.create({"name": "gaussian", "sigma": "learned", "init_sigma": 1.0, "clip": True})
    actor, critic = build_actor_critic(mlp_cfg(shared_trunk=True), gaussian, Unbounded((4,)), Bounded(-1.0, 1.0, (2,)))
    policy, states = collection_policy(actor, critic), TensorDict({"observation": torch.randn(5, 4)}, [5])
    assert policy.out_keys == [*actor.out_keys, "state_value"]
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        assert torch.equal(policy(states.clone())["state_value"], critic(states.clone())["state_value"])
    own_actor, own_critic = build_actor_critic(mlp_cfg(shared_trunk=False), CATEGORICAL, Unbounded((4,)), Categorical(3))
    assert collection_policy(own_actor, own_critic).out_keys == own_actor.out_keys
    nature_actor = build_actor_critic(nature_cfg(shared_trunk=True), CATEGORICAL, FRAMES, Categorical(6))[0]
    with pytest.raises(ValueError, match="value_head must be a plain module on the actor's trunk output 'hidden'"):
        CategoricalSampler(nature_actor, value_head=TensorDictModule(nn.Linear(512, 1), ["observation"], ["state_value"]))


def test_a_broken_chain_is_not_sampled_lean():
    """A head that does not read the trunk's output: the collector runs the actor itself."""
    from tensordict.nn import TensorDictModule
    from torchrl.modules import SafeProbabilisticModule, SafeProbabilisticTensorDictSequential

    def actor(head_in_key):
        trunk = TensorDictModule(nn.Linear(4, 4), ["observation"], ["hidden"])
        head = TensorDictModule(nn.Linear(4, 3), [head_in_key], ["logits"])
        sampling = SafeProbabilisticModule(
            ["logits"], ["action"], distribution_class=torch.distributions.Categorical, return_log_prob=True, spec=Categorical(3)
        )
        return SafeProbabilisticTensorDictSequential(trunk, head, sampling)

    chained, broken = actor("hidden"), actor("observation")
    assert is_lean_categorical(chained, shared_trunk=True) and isinstance(collection_policy(chained), CategoricalSampler)
    assert not is_lean_categorical(broken, shared_trunk=True) and collection_policy(broken) is broken


# ----------------------------------------------------------------------------- a bf16 update against the fp32 one
def _one_update(network_cfg, observation_spec, data, precision):
    torch.manual_seed(0)  # the same initial weights in both precisions
    actor, critic = build_actor_critic(network_cfg, CATEGORICAL, observation_spec, Categorical(6), precision=precision)
    loss = A2CLoss(actor, critic, entropy_coeff=0.01, critic_coeff=0.5)
    params = list(loss.parameters())
    before = [p.detach().clone() for p in params]
    optimizer = torch.optim.SGD(params, lr=0.1)
    out = loss(data)
    total = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
    optimizer.zero_grad()
    total.backward()
    optimizer.step()
    losses = {key: out[key].item() for key in ("loss_objective", "loss_critic", "entropy")}
    return losses, before, [p.detach().clone() for p in params]


@pytest.mark.parametrize(
    "network_cfg, observation",
    [
        (nature_cfg(shared_trunk=True), lambda g: torch.randint(0, 256, (32, 4, 84, 84), dtype=torch.uint8, generator=g)),
        (mlp_cfg(hidden=(64, 64)), lambda g: torch.randn(64, 8, generator=g)),
    ],
    ids=["nature_cnn_shared", "mlp_separate"],
)
def test_bf16_update_stays_close_to_float32(network_cfg, observation):
    """One A2C loss + backward + SGD step from the same weights on the same batch, float32 vs bfloat16.

    Tolerances: bfloat16 keeps 8 significant bits, each cast rounds by at most 2^-9 (0.2%),
    and matmuls / convolutions accumulate in float32. The forward values agree to ~0.1%:
    over 5 seeds the losses differed by at most 4e-4 (bounds: 1% + 2e-3). The gradients of
    the first convolutions are sums over many positions and samples that mostly cancel (random
    frames and targets), which amplifies the relative error: at worst 16% for one tensor and
    22% of a tensor's largest step for one element, 7% for the whole update vector (cosine
    0.997) over those seeds. Bounds: about twice those; a missing or wrong-signed gradient
    would give 100% or 200%.
    """
    g = torch.Generator().manual_seed(1)
    obs = observation(g)
    n = obs.shape[0]
    spec = FRAMES if obs.dtype == torch.uint8 else Unbounded((obs.shape[-1],))
    data = TensorDict(
        {
            "observation": obs,
            "action": torch.randint(0, 6, (n,), generator=g),
            "advantage": torch.randn(n, 1, generator=g),
            "value_target": torch.randn(n, 1, generator=g),
        },
        [n],
    )
    l32, before32, after32 = _one_update(network_cfg, spec, data, torch.float32)
    l16, before16, after16 = _one_update(network_cfg, spec, data, BF16)
    assert all(torch.equal(a, b) for a, b in zip(before32, before16, strict=True))
    assert all(p.dtype == torch.float32 for p in after16)
    for key in l32:
        assert abs(l16[key] - l32[key]) <= 0.01 * abs(l32[key]) + 2e-3, (key, l16[key], l32[key])
    step32 = [a - b for a, b in zip(after32, before32, strict=True)]
    step16 = [a - b for a, b in zip(after16, before16, strict=True)]
    flat32, flat16 = torch.cat([s.flatten() for s in step32]), torch.cat([s.flatten() for s in step16])
    assert (flat16 - flat32).norm() <= 0.15 * flat32.norm()
    assert nn.functional.cosine_similarity(flat16, flat32, dim=0) >= 0.99
    for s32, s16, p32, p16 in zip(step32, step16, after32, after16, strict=True):
        assert (s16 - s32).norm() <= 0.35 * s32.norm() + 1e-7
        assert (p16 - p32).abs().max() <= 0.5 * s32.abs().max() + 1e-7  # the updated parameters


@pytest.mark.parametrize("algo", ["reinforce", "a2c", "online_ac", "qac", "ppo"])
@pytest.mark.parametrize("shared_trunk", [False, True])
def test_every_loss_and_estimator_stays_float32_around_bf16_networks(algo, shared_trunk):
    from pg_modules.app.algorithms import build_loss, critic_kind

    algo_cfg = compose_cfg(f"algo={algo}", *(["algo.baseline=value"] if algo == "reinforce" else [])).algo
    kind = critic_kind(algo_cfg, "discrete")
    actor, critic = build_actor_critic(
        mlp_cfg(shared_trunk=shared_trunk), CATEGORICAL, Unbounded((4,)), Categorical(2), critic_kind=kind, precision=BF16
    )
    loss = build_loss(algo_cfg, actor, critic)
    n = 10
    data = TensorDict(
        {
            "observation": torch.randn(n, 4),
            "action": torch.randint(0, 2, (n,)),
            "action_log_prob": torch.full((n,), -0.69),
            "next": {
                "observation": torch.randn(n, 4),
                "reward": torch.randn(n, 1),
                "done": torch.zeros(n, 1, dtype=torch.bool),
                "terminated": torch.zeros(n, 1, dtype=torch.bool),
            },
        },
        [n],
    )
    if algo != "reinforce":
        with torch.no_grad():
            loss.value_estimator(data)
        assert data["value_target"].dtype == torch.float32
    out = loss(data)
    total = sum(value for key, value in out.items() if key.startswith("loss_"))
    assert total.dtype == torch.float32
    total.backward()
    assert all(p.dtype == torch.float32 and (p.grad is None or p.grad.dtype == torch.float32) for p in loss.parameters())


def test_inference_runs_a_low_precision_copy_that_follows_the_weights():
    """Without autograd the wrapper runs a bf16 copy of the network (no per-call weight casts):
    the same outputs as autocast on the float32 network, refreshed after every optimizer step;
    parameters and state dict untouched."""
    from pg_modules.modules.networks import nature_cnn
    from pg_modules.modules.precision import Autocast

    torch.manual_seed(0)
    net = Autocast(nature_cnn(6), torch.bfloat16)
    frames = torch.randint(0, 255, (5, 4, 84, 84), dtype=torch.uint8)
    keys = set(net.state_dict())
    optimizer = torch.optim.SGD(net.parameters(), lr=0.1)
    for _ in range(2):
        with torch.no_grad():
            fast = net(frames)
            with torch.autocast("cpu", dtype=torch.bfloat16):
                expected = net.module(frames).float()
        assert torch.equal(fast, expected)
        assert "_copy" in net.__dict__ and all(p.dtype == torch.bfloat16 for p in net.__dict__["_copy"].parameters())
        net(frames).square().mean().backward()  # with autograd: the network itself
        assert all(p.grad is not None and p.dtype == torch.float32 for p in net.parameters())
        optimizer.step()
        optimizer.zero_grad()
    assert set(net.state_dict()) == keys and all(p.dtype == torch.float32 for p in net.parameters())
    assert len(list(net.parameters())) == len(list(net.module.parameters())), "the copy is no submodule"


def test_target_weights_written_through_data_are_seen_without_autograd():
    """Weights that do not require grad (target networks, moved by TorchRL's SoftUpdate through
    ``.data``, which no version counter sees) run as autocast runs them: never a stale copy."""
    from pg_modules.modules.precision import Autocast

    net = Autocast(nn.Sequential(nn.Linear(4, 8), nn.ReLU(), nn.Linear(8, 1)), torch.bfloat16)
    for p in net.parameters():
        p.requires_grad_(False)
    x = torch.randn(16, 4)
    with torch.no_grad():
        before = net(x)
        for p in net.parameters():
            p.data.mul_(2.0)
        after = net(x)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            expected = net.module(x).float()
    assert torch.equal(after, expected) and not torch.equal(after, before)
