"""pg_modules.app.trainers.optim: flat parameters, clipping, the optimizer kernels; and the trainer's CSV rows."""

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from torch import nn

from pg_modules.app.trainers import OnPolicyTrainer
from pg_modules.app.trainers.optim import RMSprop, clip_grad_norm, flatten_parameters, make_optimizer
from tests.helpers import compose_cfg


def _nets(seed=0):
    torch.manual_seed(seed)
    return nn.Sequential(nn.Linear(4, 16), nn.Tanh(), nn.Linear(16, 3)), nn.Sequential(
        nn.Linear(4, 8), nn.Tanh(), nn.Linear(8, 1)
    )


def _loss(actor, critic, x):
    return actor(x).logsumexp(-1).mean() + critic(x).pow(2).mean()


def test_flatten_parameters_makes_views_and_keeps_values_and_state_dicts():
    actor, critic = _nets()
    before = {
        **{f"a.{k}": v.clone() for k, v in actor.state_dict().items()},
        **{f"c.{k}": v.clone() for k, v in critic.state_dict().items()},
    }
    params = [*actor.parameters(), *critic.parameters()]
    flat = flatten_parameters(params)
    assert flat.numel() == sum(p.numel() for p in params) and flat.grad is not None
    after = {**{f"a.{k}": v for k, v in actor.state_dict().items()}, **{f"c.{k}": v for k, v in critic.state_dict().items()}}
    for name, value in before.items():
        assert torch.equal(after[name], value), name
    for p in params:
        assert p.untyped_storage().data_ptr() == flat.untyped_storage().data_ptr()
        assert p.grad.untyped_storage().data_ptr() == flat.grad.untyped_storage().data_ptr()
    # an in-place change of the flat parameter is the modules' (the optimizer's step)
    with torch.no_grad():
        flat.add_(1.0)
    assert torch.equal(actor[0].weight, before["a.0.weight"] + 1)
    # backward accumulates into the flat gradient, in place; zeroing it zeroes every parameter's
    _loss(actor, critic, torch.randn(5, 4)).backward()
    assert flat.grad.abs().sum() > 0 and all(p.grad.abs().sum() > 0 for p in params)
    flat.grad.zero_()
    assert all(p.grad.abs().sum() == 0 for p in params)
    # a state dict loads into the views
    actor.load_state_dict({k[2:]: v for k, v in before.items() if k.startswith("a.")})
    assert torch.equal(actor[0].weight, before["a.0.weight"]) and actor[0].weight.data_ptr() != before["a.0.weight"].data_ptr()
    assert torch.equal(flat[: actor[0].weight.numel()].view_as(actor[0].weight), before["a.0.weight"])


def test_flatten_parameters_refuses_what_it_cannot_flatten():
    assert flatten_parameters([nn.Parameter(torch.zeros(3))]) is None  # one tensor: nothing to gain
    mixed = [nn.Parameter(torch.zeros(3)), nn.Parameter(torch.zeros(3, dtype=torch.float64))]
    assert flatten_parameters(mixed) is None
    frozen = [nn.Parameter(torch.zeros(3)), nn.Parameter(torch.zeros(2), requires_grad=False), nn.Parameter(torch.ones(2))]
    flat = flatten_parameters(frozen)
    assert flat.numel() == 5 and frozen[1].grad is None  # parameters without grad stay as they are


@pytest.mark.parametrize(
    "optim",
    [
        {"name": "rmsprop", "lr": 0.01, "alpha": 0.99, "eps": 1e-5},
        {"name": "adam", "lr": 0.01, "eps": 1e-8},
        {"name": "sgd", "lr": 0.1},
    ],
)
@pytest.mark.parametrize("fused", [False, True])
def test_an_optimizer_on_flat_parameters_takes_the_per_parameter_steps(optim, fused):
    """Elementwise optimizers and the clipping norm: the flat buffer changes no step."""
    cfg = OmegaConf.create(optim)
    x = torch.randn(6, 4)
    runs = []
    for flatten in (False, True):
        actor, critic = _nets()
        params = [*actor.parameters(), *critic.parameters()]
        flat = flatten_parameters(params) if flatten else None
        opt_params = [flat] if flatten else params
        optimizer = make_optimizer(cfg, opt_params, fused=fused)
        for _ in range(5):
            if flatten:
                flat.grad.zero_()
            else:
                optimizer.zero_grad(set_to_none=True)
            _loss(actor, critic, x).backward()
            norm = clip_grad_norm(opt_params, 0.1)
            optimizer.step()
        runs.append(([p.detach().clone() for p in params], norm))
    (plain, plain_norm), (flat_run, flat_norm) = runs
    torch.testing.assert_close(flat_norm, plain_norm, rtol=1e-6, atol=0)
    for got, expected in zip(flat_run, plain, strict=True):
        torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-7)


def test_clip_grad_norm_on_one_tensor_is_torchs():
    for max_norm in (0.5, 100.0, float("inf")):
        grads = torch.randn(50)
        mine, theirs = nn.Parameter(torch.zeros(50)), nn.Parameter(torch.zeros(50))
        mine.grad, theirs.grad = grads.clone(), grads.clone()
        norm = clip_grad_norm([mine], max_norm)
        expected = torch.nn.utils.clip_grad_norm_([theirs], max_norm)
        assert torch.equal(norm, expected) and torch.equal(mine.grad, theirs.grad)


def test_clip_grad_norm_of_a_large_flat_tensor_is_summed_in_chunks():
    # 1.7M entries (the Nature CNN's): one float32 reduction is off by ~2e-5, the chunked one ~1e-8
    grads = torch.randn(1_686_693, generator=torch.Generator().manual_seed(0)) * 1e-3
    exact = float(grads.double().norm())
    mine = nn.Parameter(torch.zeros_like(grads))
    mine.grad = grads.clone()
    norm = clip_grad_norm([mine], 0.5)
    assert abs(float(norm) / exact - 1) < 1e-6
    assert abs(float(mine.grad.double().norm()) - 0.5 * exact / (exact + 1e-6)) < 1e-6


def test_make_optimizer_runs_one_tensor_on_the_plain_kernel():
    adam = OmegaConf.create({"name": "adam", "lr": 0.01, "eps": 1e-8})
    assert make_optimizer(adam, [nn.Parameter(torch.zeros(3))]).defaults["foreach"] is False
    assert make_optimizer(adam, [nn.Parameter(torch.zeros(3)), nn.Parameter(torch.zeros(2))]).defaults["foreach"] is True
    assert make_optimizer(adam, [nn.Parameter(torch.zeros(3))], fused=True).defaults["fused"] is True
    rmsprop = OmegaConf.create({"name": "rmsprop", "lr": 0.01, "alpha": 0.99, "eps": 1e-5})
    assert type(make_optimizer(rmsprop, [nn.Parameter(torch.zeros(3))])) is RMSprop


@pytest.mark.parametrize(
    "dtype, eps, tiny_grad",
    [
        (torch.float32, 1e-5, 1e-20),  # A2C's eps: the floor under the square root
        (torch.float32, 1e-8, 1e-20),  # PyTorch's default eps
        (torch.float32, 1e-13, 1e-20),  # eps + sqrt(tiny) != eps: PyTorch's square root
        (torch.float64, 1e-8, 1e-160),
    ],
)
def test_rmsprop_steps_as_torchs_bit_for_bit(dtype, eps, tiny_grad):
    """Entries with no gradient (zeros in the average), with gradients whose squares are
    subnormal, with ordinary ones, some going dead halfway; two parameter groups. The parameters
    and the averages equal PyTorch's RMSprop's at every step, and the state dicts are swappable."""
    generator = torch.Generator().manual_seed(0)
    sizes = (3000, 40)
    start = [torch.randn(n, generator=generator, dtype=dtype) for n in sizes]
    for values in start:  # where the gradients are tiny, so are the steps: they show only on tiny weights
        values[len(values) // 3 : 2 * (len(values) // 3)] = 0.0
    ours_params = [nn.Parameter(values) for values in start]
    torch_params = [nn.Parameter(p.detach().clone()) for p in ours_params]
    groups = lambda params: [{"params": params[:1]}, {"params": params[1:], "lr": 0.05, "alpha": 0.9}]  # noqa: E731
    ours = RMSprop(groups(ours_params), lr=7e-4, alpha=0.99, eps=eps)
    theirs = torch.optim.RMSprop(groups(torch_params), lr=7e-4, alpha=0.99, eps=eps)
    tiny = torch.finfo(dtype).tiny
    subnormal_seen = False
    for step in range(40):
        for mine, their in zip(ours_params, torch_params, strict=True):
            grad = torch.randn(mine.shape, generator=generator, dtype=dtype)
            third = mine.numel() // 3
            grad[:third] = 0.0  # never a gradient: the average stays 0
            grad[third : 2 * third] *= tiny_grad  # squares below the smallest normal number
            if step >= 20:
                grad[-10:] = 0.0  # gone dead: the average decays
            mine.grad, their.grad = grad.clone(), grad.clone()
        ours.step()
        theirs.step()
        for mine, their in zip(ours_params, torch_params, strict=True):
            assert torch.equal(mine, their), step
            average = ours.state[mine]["square_avg"]
            assert torch.equal(average, theirs.state[their]["square_avg"]), step
            subnormal_seen |= bool(((average > 0) & (average < tiny)).any())
    assert subnormal_seen
    assert ours.state[ours_params[0]]["step"] == theirs.state[torch_params[0]]["step"] == 40
    state = ours.state_dict()
    torch.testing.assert_close(state, theirs.state_dict(), rtol=0, atol=0)
    ours.load_state_dict(theirs.state_dict())  # a checkpoint from torch's optimizer goes on in ours


@pytest.mark.parametrize("option", [{"momentum": 0.9}, {"centered": True}, {"weight_decay": 0.1}, {"maximize": True}])
def test_rmsprop_refuses_the_options_it_does_not_compute(option):
    name = next(iter(option))
    with pytest.raises(ValueError, match=f"RMSprop: {name}=.* is not supported"):
        RMSprop([{"params": [nn.Parameter(torch.zeros(2))], **option}])
    with pytest.raises(ValueError, match="complex parameters"):
        RMSprop([nn.Parameter(torch.zeros(2, dtype=torch.complex64))])


def test_on_policy_trainer_steps_one_flat_parameter_and_resumes(tmp_path):
    steps = [
        "algo=a2c",
        "total_frames=320",
        "eval.interval_frames=0",
        "eval.episodes=2",
        "eval.max_steps=50",
        "env.num_envs=4",
        "collector.steps_per_env=16",
        "logger.progress_bar=false",
    ]
    trainer = OnPolicyTrainer(compose_cfg(*steps), tmp_path / "a")
    assert trainer.parameters == [trainer.flat_parameters]
    assert [p for group in trainer.optimizer.param_groups for p in group["params"]] == [trainer.flat_parameters]
    trainer.train()
    weights = {k: v.clone() for k, v in trainer.loss.state_dict().items()}
    resumed = OnPolicyTrainer(compose_cfg(*steps, "total_frames=640", f"resume={tmp_path / 'a'}"), tmp_path / "b")
    for name, value in resumed.loss.state_dict().items():
        assert torch.equal(value, weights[name]), name
    state = resumed.optimizer.state[resumed.flat_parameters]
    assert state["square_avg"].shape == resumed.flat_parameters.shape and state["square_avg"].abs().sum() > 0
    assert resumed.train()["frames"] >= 640


def test_csv_rows_every_logger_interval_frames_with_the_means_in_between(tmp_path):
    """Rows at each ``logger.interval_frames`` and at the end; a row's loss is the mean of the
    gradient steps since the previous row (the updates' own losses, recorded here)."""
    cfg = compose_cfg(
        "algo=a2c",
        "total_frames=640",
        "eval.interval_frames=0",
        "eval.episodes=2",
        "eval.max_steps=50",
        "env.num_envs=4",
        "collector.steps_per_env=16",
        "logger.progress_bar=false",
        "logger.interval_frames=192",
    )
    trainer = OnPolicyTrainer(cfg, tmp_path)
    recorded = []
    original = trainer._gradient_step

    def record(batch, grad_norm=True):
        losses, norm = original(batch, grad_norm)
        recorded.append(float(losses["loss_objective"]))
        return losses, norm

    trainer._gradient_step = record
    trainer.train()
    rows = np.loadtxt(tmp_path / "logs" / "scalars" / "train" / "loss_objective.csv", delimiter=",", ndmin=2)
    # batches of 64 frames: rows at 64 (the first batch), 256, 448, 640 (every 192 frames and the end)
    assert rows[:, 0].tolist() == [64, 256, 448, 640]
    np.testing.assert_allclose(
        rows[:, 1], [recorded[0], np.mean(recorded[1:4]), np.mean(recorded[4:7]), np.mean(recorded[7:10])], rtol=1e-5
    )


def test_a_flat_step_is_seen_by_caches_keyed_on_parameter_versions():
    """The parameters share the flat buffer's version counter: a step on the flat parameter
    refreshes the bf16 weight copy a no-grad Autocast call runs from (a stale copy would collect
    with the old policy)."""
    from pg_modules.modules.precision import autocast

    torch.manual_seed(0)
    net = nn.Sequential(nn.Linear(4, 8), nn.Tanh(), nn.Linear(8, 2))
    low = autocast(net, torch.bfloat16, device_type="cpu")
    flat = flatten_parameters(net.parameters())
    x = torch.randn(3, 4)
    versions = [p._version for p in net.parameters()]
    with torch.no_grad():
        before = low(x)
        flat.add_(0.5)
        after = low(x)
    assert all(p._version > v for p, v in zip(net.parameters(), versions, strict=True))
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        expected = net(x).float()
    assert not torch.equal(before, after) and torch.equal(after, expected)


def test_a_checkpoint_from_before_the_flat_buffer_resumes_with_its_optimizer_state(tmp_path, monkeypatch):
    """A run saved with per-parameter optimizer state (the parameters not flattened, as before
    the flat buffer) resumes in a flat trainer with the same moments, concatenated."""
    import pg_modules.app.trainers.on_policy as on_policy

    steps = [
        "algo=a2c",
        "optim=adam",
        "total_frames=256",
        "eval.interval_frames=0",
        "eval.episodes=2",
        "eval.max_steps=50",
        "env.num_envs=4",
        "collector.steps_per_env=16",
        "logger.progress_bar=false",
    ]
    with monkeypatch.context() as patch:
        patch.setattr(on_policy, "flatten_parameters", lambda params: None)
        old = OnPolicyTrainer(compose_cfg(*steps), tmp_path / "old")
        assert old.flat_parameters is None and len(old.parameters) > 1
        old.train()
    saved = old.optimizer.state_dict()
    resumed = OnPolicyTrainer(compose_cfg(*steps, "total_frames=512", f"resume={tmp_path / 'old'}"), tmp_path / "new")
    state = resumed.optimizer.state[resumed.flat_parameters]
    for key in ("exp_avg", "exp_avg_sq"):
        expected = torch.cat([saved["state"][i][key].reshape(-1) for i in saved["param_groups"][0]["params"]])
        assert torch.equal(state[key], expected), key
    assert float(state["step"]) == float(saved["state"][0]["step"]) == 4
    assert resumed.train()["frames"] >= 512


@pytest.mark.parametrize("name, flat", [("adam", True), ("adam", False), ("sgd", True), ("rmsprop", True)])
def test_every_optimizer_step_counts_as_a_change_of_the_parameters(name, flat):
    """Fused kernels write in place without bumping version counters; make_optimizer bumps them,
    so the bf16 weight copy a collector runs from is refreshed after every step (before, PPO's
    fused Adam left the collector on its first weights: PPO Pong stayed at -21)."""
    from pg_modules.modules.precision import Autocast

    torch.manual_seed(0)
    net = nn.Sequential(nn.Linear(4, 16), nn.ReLU(), nn.Linear(16, 3))
    wrapped = Autocast(net, torch.bfloat16, "cpu")
    params = [flatten_parameters(net.parameters())] if flat else list(net.parameters())
    cfg = OmegaConf.create({"name": name, "lr": 0.1, "eps": 1e-5, "alpha": 0.99})
    optimizer = make_optimizer(cfg, params, fused=True)
    x = torch.randn(8, 4)
    for _ in range(3):
        with torch.no_grad():
            cached = wrapped(x)  # from the bf16 copy
        fresh = wrapped(x.requires_grad_())  # autocast over the float32 weights
        torch.testing.assert_close(cached, fresh.detach(), rtol=0, atol=0)
        for p in net.parameters():
            p.grad = None if not flat else p.grad
        fresh.sum().backward()
        optimizer.step()
        x = x.detach()
