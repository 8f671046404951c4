"""The batched model-reference training (armsim.training.ann_mrc.bptt): the folded plant model and
the hand-written forward and backward pass against torch (the definition in
``armsim.training.ann_mrc.net.closed_loop`` and autograd), and a group of points trained at once
against each point trained alone.

The loop and its gradients agree with torch to about 1e-13 (checked at 1e-10). A point
trained in a group gets the bits of its training alone: weights, loss history and best epoch
(checked exactly). It has to be exact: when the networks were padded to one size instead,
the roundings of the longer sums (1e-16) grew over the sweep's 500 epochs into weights 0.09
apart and a best validation loss 0.34 % off (best epoch 335 against 401).
"""

import numpy as np
import pytest
import torch

from armsim.training.ann_mrc.bptt import (
    ClosedLoop,
    StackedNets,
    blocks,
    clip_per_point,
    fold_plant,
    train_controllers,
)
from armsim.training.ann_mrc.narx import frozen_plant, plant_from_checkpoint
from armsim.training.ann_mrc.net import ControllerNet, closed_loop
from armsim.training.ann_mrc.train import AnnMrcTrainConfig, train_controller
from controllers.ann_mrc import DEFAULT_CHECKPOINT
from controllers.ann_mrc.checkpoint import read_checkpoint


@pytest.fixture(scope="module")
def plants():
    """The shipped plant model and a second one (its weights scaled by 1.05)."""
    meta, arrays, _ = read_checkpoint(DEFAULT_CHECKPOINT)
    a = plant_from_checkpoint(meta, arrays)
    state = {k: v.numpy() * (1.05 if k.endswith("weight") else 1.0)
             for k, v in a.state_dict().items()}
    return a, frozen_plant(meta["plant"], state)


def _folded(plant):
    return fold_plant({k: v.numpy() for k, v in plant.state_dict().items()},
                      plant.angle_delays, plant.voltage_delays)


def test_folded_plant_is_the_narx_model(plants):
    plant = plants[1]
    rng = np.random.default_rng(0)
    y, u, p = rng.uniform(-1, 1, (50, 3)), rng.uniform(-24, 24, (50, 3)), rng.uniform(0, 1, 50)
    with torch.no_grad():
        want = plant(torch.as_tensor(y), torch.as_tensor(u), torch.as_tensor(p)).numpy()
    f = _folded(plant)
    x = np.column_stack([y, u, np.sin(y[:, 0]), p * np.sin(y[:, 0]), p, np.ones(50)])
    got = np.column_stack([np.tanh(x @ f.hidden_w.T), x]) @ f.out_w
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


@pytest.mark.parametrize("activation", ["sigmoid", "tanh"])
def test_loop_and_gradients_equal_torch_autograd(plants, activation):
    torch.manual_seed(1)
    delays = (2, 2, 1)
    nets = [ControllerNet(h, delays, activation, 24.0).double() for h in (3, 7)]
    stack = StackedNets(nets)
    rng = np.random.default_rng(0)
    r, p = rng.uniform(-0.8, 0.8, (2, 16, 40)), rng.uniform(0, 1, (2, 16))
    loop = ClosedLoop([_folded(pl) for pl in plants], stack.sizes, delays, 24.0, 16, 40)
    wt, w2t = stack.tanh_form()
    y = loop.forward(wt, w2t, r, p).copy()
    target = rng.uniform(-0.5, 0.5, y.shape)
    grads = stack.param_grads(loop.backward(2 * (y - target) / (16 * 40), wt, w2t))
    assert [b[1] for b in stack.blocks] == [3, 7]  # one block per size: point i in block i
    for i, (net, plant) in enumerate(zip(nets, plants, strict=True)):
        yt, _ = closed_loop(net, plant, torch.as_tensor(r[i]), torch.as_tensor(p[i]))
        ((yt - torch.as_tensor(target[:, i].T)) ** 2).mean().backward()
        np.testing.assert_allclose(y[:, i].T, yt.detach().numpy(), rtol=0, atol=1e-10)
        for name, g in (("w1", net.hidden.weight.grad), ("b1", net.hidden.bias.grad),
                        ("w2", net.out.weight.grad[0]), ("b2", net.out.bias.grad)):
            np.testing.assert_allclose(grads[i][name][0], g.numpy().reshape(
                grads[i][name][0].shape), rtol=1e-10, atol=1e-13, err_msg=name)


def test_blocks_of_one_size():
    assert blocks([2, 2, 5, 7, 7]) == [(slice(0, 2), 2), (slice(2, 3), 5), (slice(3, 5), 7)]
    with pytest.raises(ValueError, match="adjacent"):
        blocks([2, 5, 2])


def test_clipping_is_per_point():
    grads = {"a": np.array([[3.0, 4.0], [0.3, 0.4]]), "b": np.zeros((2, 1))}
    norms = clip_per_point(grads, 1.0)
    np.testing.assert_allclose(norms, [5.0, 0.5])
    np.testing.assert_allclose(grads["a"], [[0.6, 0.8], [0.3, 0.4]], rtol=1e-6)


def _tiny(hidden: int, seed: int) -> AnnMrcTrainConfig:
    # two batches per epoch: per-point batch order, two steps of Adam per epoch
    return AnnMrcTrainConfig(hidden=hidden, seed=seed, epochs=30, n_sequences=16, batch_size=8,
                       n_validation=4, sequence_s=1.0)


def test_a_group_trains_each_point_bit_for_bit_as_alone(plants):
    # (hidden, seed, plant): sizes out of order and repeated, two seeds, two plant models
    points = [(5, 0, 0), (2, 1, 1), (5, 2, 0), (3, 0, 0), (2, 0, 1)]
    cfgs = [_tiny(h, s) for h, s, _ in points]
    group = train_controllers([plants[k] for *_, k in points], cfgs)
    for (h, _, k), cfg, (net, rep) in zip(points, cfgs, group, strict=True):
        alone_net, alone = train_controller(plants[k], cfg)
        assert rep == alone  # loss histories, best loss and epoch, to the last bit
        for key, arr in net.arrays().items():
            assert np.array_equal(arr, alone_net.arrays()[key]), key
        assert net.hidden.weight.shape[0] == h
    assert group[0][1]["history"] != group[3][1]["history"]  # same seed, other size


def test_a_group_refuses_points_that_differ_in_their_training():
    cfgs = [_tiny(2, 0), AnnMrcTrainConfig(hidden=2, epochs=31, n_sequences=16, batch_size=8,
                                     n_validation=4, sequence_s=1.0)]
    with pytest.raises(ValueError, match="share every training setting"):
        train_controllers([None, None], cfgs)
    with pytest.raises(ValueError, match="one plant model per config"):
        train_controllers([None], cfgs)
