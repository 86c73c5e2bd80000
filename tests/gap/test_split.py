"""Time-block split (``ddc.gap.dataset.assign_split``): events decide their blocks' side as a whole."""
from types import SimpleNamespace

import numpy as np
import pytest

from ddc.gap.dataset import assign_split


def _ds(nb=10, per=3):
    return SimpleNamespace(blocks=[{"windows": list(range(b * per, (b + 1) * per))} for b in range(nb)])


def _held(ds):
    return {b for b, blk in enumerate(ds.blocks) if blk["split"] == "heldout"}


def test_an_event_straddling_a_block_boundary_is_held_out_whole():
    # cartpole-7-002: the push overlapped blocks 8 and 9; alternating by block sent 9 (most of it) to train
    ds = _ds()
    tr, ho = assign_split(ds, 0.3, [[8, 9]])
    assert {8, 9} <= _held(ds)
    assert set(ho) >= set(range(24, 30)) and not set(ho) & set(tr)
    assert sorted(np.concatenate([tr, ho])) == list(range(30))  # nothing dropped


def test_events_alternate_and_a_shared_block_keeps_the_first_events_side():
    ds = _ds()
    assign_split(ds, 0.3, [[2, 3], [3, 4], [7]])
    held = _held(ds)
    assert {2, 3, 7} <= held and 4 not in held
    assert all(ds.blocks[b]["has_event"] for b in (2, 3, 4, 7)) and not ds.blocks[0]["has_event"]


def test_single_int_events_and_the_held_out_fraction():
    ds = _ds()
    assign_split(ds, 0.3, [1, 5])  # one block each: 1 held, 5 train
    held = _held(ds)
    assert 1 in held and 5 not in held and len(held) == 3
    ds = _ds()
    assign_split(ds, 0.3, [])
    assert len(_held(ds)) == 3


def test_bad_event_blocks_and_too_few_blocks_raise():
    with pytest.raises(ValueError, match="block 12"):
        assign_split(_ds(), 0.3, [[3], [12]])
    with pytest.raises(ValueError, match="at least 2 time blocks"):
        assign_split(_ds(nb=1), 0.3, [])
