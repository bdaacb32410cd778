"""SAM / MobileSAM backends: clear errors without weights; the everything-mode path with an untrained model."""

from __future__ import annotations

import numpy as np
import pytest

from nvp_hri.errors import ConfigError
from nvp_hri.perception import build_segmenter


def test_sam_without_a_checkpoint_names_the_flag_and_where_to_get_weights():
    with pytest.raises(ConfigError, match=r"--sam-checkpoint.*segment-anything#model-checkpoints"):
        build_segmenter("sam")
    from nvp_hri.perception.segmentation.sam import SamSegmenter

    with pytest.raises(ConfigError, match="not found"):
        SamSegmenter(model_type="vit_l", checkpoint="/nonexistent/sam_vit_l_0b3195.pth")
    with pytest.raises(ConfigError, match="known: vit_h, vit_l, vit_b"):
        SamSegmenter(model_type="vit_x", checkpoint="x")
    with pytest.raises(ConfigError, match="--sam-checkpoint"):
        build_segmenter("mobilesam")


def _sam_importable() -> str | None:
    try:
        import segment_anything  # noqa: F401  (imports torchvision)
    except Exception as exc:  # ImportError, or torchvision's C ops missing beside this torch
        return f"segment-anything / torchvision not usable here ({type(exc).__name__}: {exc})"
    return None


@pytest.mark.skipif(_sam_importable() is not None, reason=str(_sam_importable()))
def test_randomly_initialised_vit_b_runs_the_everything_mode_through_the_shared_path():
    from nvp_hri.perception.segmentation.sam import SamSegmenter
    from test_perception_masks import BOX_A, coloured_frame

    frame = coloured_frame([(BOX_A, (200, 40, 40))])
    seg = SamSegmenter(model_type="vit_b", random_init=True, points_per_side=4, max_side=256)
    masks = seg.segment(frame)  # untrained: any masks at all, but they must obey the contract
    assert seg.last_stats is not None and seg.last_stats.proposals >= 0
    for m in masks:
        assert m.shape == frame.shape and m.dtype == bool
    union = np.zeros(frame.shape, int)
    for m in masks:
        union += m
    assert union.max() <= 1  # disjoint


def _mobilesam_importable() -> str | None:
    try:
        from nvp_hri.perception.segmentation.sam import _mobile_sam

        _mobile_sam()
        import torchvision  # noqa: F401
    except Exception as exc:
        return f"MobileSAM / torchvision not usable here ({type(exc).__name__}: {exc})"
    return None


@pytest.mark.skipif(_mobilesam_importable() is not None, reason=str(_mobilesam_importable()))
def test_randomly_initialised_mobilesam_runs_through_the_shared_path():
    from nvp_hri.perception.segmentation.sam import MobileSamSegmenter
    from test_perception_masks import BOX_A, coloured_frame

    frame = coloured_frame([(BOX_A, (200, 40, 40))])
    seg = MobileSamSegmenter(random_init=True, points_per_side=4)
    masks = seg.segment(frame)
    assert seg.last_stats is not None
    assert sum(m.astype(int) for m in masks).max(initial=0) <= 1 if masks else True
