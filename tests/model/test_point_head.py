"""The PointHead's optional input norm: what it removes, and that the plain head is unchanged."""

import torch

from lerobot_autotraces.model.point_modules import PointHead


def test_the_input_norm_reads_what_tells_states_apart_not_what_they_share():
    torch.manual_seed(0)
    states = torch.randn(4, 8)
    shared = 40.0  # the language model's last states share a large component
    normed, plain = PointHead(8, 16, input_norm=True), PointHead(8, 16)
    torch.testing.assert_close(normed(3.0 * states + shared), normed(states), atol=1e-4, rtol=0)
    assert not torch.allclose(plain(3.0 * states + shared), plain(states), atol=1e-2)


def test_the_plain_head_holds_the_weights_older_checkpoints_saved():
    assert sorted(PointHead(8, 16).state_dict()) == [
        "mlp.0.bias",
        "mlp.0.weight",
        "mlp.2.bias",
        "mlp.2.weight",
    ]
    assert "input_norm.weight" in PointHead(8, 16, input_norm=True).state_dict()
