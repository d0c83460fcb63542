"""bfloat16 inference pads its batch to a few sizes (oneDNN keeps kernels per shape; unpadded,
a planner's ever-changing K grew the server's memory without bound)."""

from __future__ import annotations

import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from sqpd_core.dynamics.features import EgoBatch
from sqpd_core.dynamics.sqpdnet import _pad_rows, bucket_rows


@settings(max_examples=500, deadline=None, database=None)
@given(st.integers(1, 10**6))
def test_a_bucket_holds_the_rows_with_at_most_a_quarter_more(rows: int) -> None:
    b = bucket_rows(rows)
    assert rows <= b <= max(rows, 1.25 * rows)
    assert bucket_rows(b) == b


def test_few_sizes_per_doubling() -> None:
    sizes = {bucket_rows(n) for n in range(65, 2**16 + 1)}
    assert len(sizes) <= 4 * 10 + 1  # 10 doublings from 64 to 65536


def test_padding_repeats_the_first_row_and_keeps_the_real_ones() -> None:
    rng = np.random.default_rng(0)
    egos = EgoBatch(torch.tensor(rng.normal(size=(5, 3)), dtype=torch.float32),
                    torch.tensor(rng.normal(size=(5, 2, 3)), dtype=torch.float32),
                    torch.tensor(rng.random((5, 2)) > 0.5), torch.zeros(5, 4))
    padded = _pad_rows(egos, 8)
    for name in ("ego", "objects", "object_mask", "action"):
        a, b = getattr(egos, name), getattr(padded, name)
        assert b.shape[0] == 8 and torch.equal(b[:5], a)
        assert torch.equal(b[5:], a[:1].expand_as(b[5:]))
    assert _pad_rows(egos, 5) is egos
