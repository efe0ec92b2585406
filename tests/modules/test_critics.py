import torch
from tensordict import TensorDict
from torch import nn
from torchrl.modules import ValueOperator

from pg_modules.modules import ConcatInputs, action_value_critic, state_action_value_critic, value_critic


def test_value_critic_keys():
    critic = value_critic(nn.Linear(4, 1), "obs", out_key=("critic", "v"))
    assert isinstance(critic, ValueOperator) and critic.in_keys == ["obs"] and critic.out_keys == [("critic", "v")]
    assert critic(TensorDict({"obs": torch.zeros(2, 5, 4)}, [2, 5]))["critic", "v"].shape == (2, 5, 1)


def test_action_value_critic_writes_one_value_per_action():
    net = nn.Linear(4, 3)
    critic = action_value_critic(net)
    assert critic.out_keys == ["action_value"]
    x = torch.randn(2, 5, 4)
    td = critic(TensorDict({"observation": x}, [2, 5]))
    torch.testing.assert_close(td["action_value"], net(x))


def test_state_action_value_critic_concatenates_observation_then_action():
    net = nn.Linear(3 + 2, 1)
    critic = state_action_value_critic(net)
    assert critic.in_keys == ["observation", "action"] and critic.out_keys == ["state_action_value"]
    s, a = torch.randn(4, 7, 3), torch.randn(4, 7, 2)
    td = critic(TensorDict({"observation": s, "action": a}, [4, 7]))
    torch.testing.assert_close(td["state_action_value"], net(torch.cat([s, a], -1)))
    # the order of in_keys is the order of concatenation
    swapped = state_action_value_critic(net, in_keys=("act", "obs"), out_key="q")
    out = swapped(TensorDict({"obs": s, "act": a}, [4, 7]))
    torch.testing.assert_close(out["q"], net(torch.cat([a, s], -1)))


def test_concat_inputs_casts_integer_actions():
    out = ConcatInputs(nn.Identity())(torch.zeros(2, 3), torch.tensor([[0, 1], [1, 0]]))
    assert out.dtype == torch.float32 and out[:, 3:].tolist() == [[0.0, 1.0], [1.0, 0.0]]
