"""The bit-packed views of the demonstrations (ucmar.training.demonstration_steps)."""

import pytest
import torch

from ucmar.training.demonstration_steps import pack_views, unpack_views


def test_a_row_of_eleven_cells_packs_into_two_bytes_most_significant_bit_first():
    view = torch.zeros(1, 11, 11)
    view[0, 0] = torch.tensor([1, 0, 1, 1, 0, 0, 0, 0, 1, 0, 1], dtype=torch.float32)
    packed = pack_views(view)
    assert packed.dtype == torch.uint8 and packed.shape == (1, 11, 2)
    # 1011 0000 = 176; 101 then 5 padding zeros = 1010 0000 = 160
    assert packed[0, 0].tolist() == [176, 160]
    assert packed[0, 1:].eq(0).all()


def test_unpacking_gives_back_the_float_views_at_any_batch_shape():
    gen = torch.Generator().manual_seed(0)
    view = torch.randint(0, 2, (5, 3, 7, 11, 11), generator=gen).float()
    back = unpack_views(pack_views(view))
    assert back.dtype == torch.float32 and torch.equal(back, view)


def test_a_view_that_is_not_zero_one_is_refused_by_value():
    view = torch.zeros(2, 3, 3)
    view[1, 2, 2] = 0.5
    with pytest.raises(ValueError, match="0/1 views.*0.5"):
        pack_views(view)
