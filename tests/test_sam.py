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


def _segment_through_the_shared_path(seg):
    """Segment a frame with one red box; check what the model proposed against what came out.

    An untrained model proposes anything (possibly nothing), so the checks are the shared path's
    contract, whatever the proposals: every proposal accounted for in the stats, masks boolean,
    of the frame's shape, disjoint, and only on pixels above the table inside the workspace."""
    from nvp_hri.perception.segmentation import frame_points_base, workspace_mask
    from test_perception_masks import BOX_A, coloured_frame

    frame = coloured_frame([(BOX_A, (200, 40, 40))])
    proposed = []
    model_propose = seg.propose

    def spy(rgb):
        out = model_propose(rgb)
        proposed.extend(out)
        return out

    seg.propose = spy
    masks = seg.segment(frame)
    st = seg.last_stats
    assert st is not None and st.proposals == len(proposed) and st.kept == len(masks)
    assert all(p.shape == frame.shape and p.dtype == bool for p in proposed)
    empty = sum(not p.any() for p in proposed)
    assert st.kept + st.background + st.specks + st.parts + st.merged + empty == st.proposals
    points, valid = frame_points_base(frame, seg.config.max_depth)
    workspace = workspace_mask(points, valid, seg.config)
    with np.errstate(invalid="ignore"):
        above = points[2] - seg.last_plane.height_at(points[0], points[1]) > seg.config.min_height_above_table
    union = np.zeros(frame.shape, int)
    for m in masks:
        assert m.shape == frame.shape and m.dtype == bool
        assert np.count_nonzero(m) >= seg.config.min_pixels
        assert not (m & ~(workspace & above)).any()  # nothing off the table or outside the workspace
        union += m
    assert union.max(initial=0) <= 1  # disjoint
    return masks


def test_the_shared_path_check_on_scripted_proposals():
    """The check above on proposals whose fate is known (it runs without torch): the whole image
    (background), the box twice (one merged), an empty mask, a speck."""
    from nvp_hri.perception.segmentation.masks2d import MaskProposalSegmenter
    from test_perception_masks import BOX_A, box_pixels

    box = box_pixels(BOX_A)

    class Scripted(MaskProposalSegmenter):
        def propose(self, rgb):
            speck = np.zeros(rgb.shape[:2], bool)
            speck[np.argwhere(box)[0][0], np.argwhere(box)[0][1]] = True
            return [np.ones(rgb.shape[:2], bool), box, box.copy(), np.zeros(rgb.shape[:2], bool), speck]

    seg = Scripted()
    (mask,) = _segment_through_the_shared_path(seg)
    st = seg.last_stats
    assert (st.proposals, st.background, st.merged, st.specks, st.kept) == (5, 1, 1, 1, 1)
    assert np.count_nonzero(mask & box) > 0.9 * np.count_nonzero(box)


@pytest.mark.skipif(_sam_importable() is not None, reason=str(_sam_importable()))
def test_randomly_initialised_vit_b_runs_the_everything_mode_through_the_shared_path():
    from nvp_hri.perception.segmentation.sam import SamSegmenter

    _segment_through_the_shared_path(SamSegmenter(model_type="vit_b", random_init=True, points_per_side=4,
                                                  max_side=256))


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

    _segment_through_the_shared_path(MobileSamSegmenter(random_init=True, points_per_side=4))
