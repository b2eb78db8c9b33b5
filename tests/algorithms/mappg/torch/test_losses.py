"""The loss pieces both phases share, against values computed by hand."""

import torch

from rllib_mappg.algorithms.mappg.torch.losses import masked_mean, value_error_loss


def test_masked_mean_of_all_masked_batch_is_zero_not_nan():
    x = torch.tensor([[1.0, 2.0]])
    assert masked_mean(x, torch.tensor([[False, False]])).item() == 0.0
    assert masked_mean(x, torch.tensor([[True, False]])).item() == 1.0


def test_value_error_loss_huber_and_mse():
    err = torch.tensor([0.5, -3.0, 20.0])
    huber = value_error_loss(err, use_huber=True, huber_delta=10.0)
    torch.testing.assert_close(huber, torch.tensor([0.125, 4.5, 10.0 * (20.0 - 5.0)]))
    mse = value_error_loss(err, use_huber=False, huber_delta=10.0)
    torch.testing.assert_close(mse, torch.tensor([0.125, 4.5, 200.0]))
