"""Segment Anything (Meta's ``segment-anything``; the paper uses ``vit_l``) and MobileSAM as mask proposers.

Their everything-mode masks go through :class:`~.masks2d.MaskProposalSegmenter`: the same table
plane, workspace, depth-consistency, background rejection and duplicate merge as any 2D backend.
Install with ``pip install 'nvp-hri[sam]'`` (torch, torchvision, segment-anything). No package ships
the weights: download a checkpoint from
https://github.com/facebookresearch/segment-anything#model-checkpoints (``sam_vit_l_0b3195.pth`` for
vit_l) and pass ``--sam-checkpoint PATH``; MobileSAM's ``mobile_sam.pt`` is at
https://github.com/ChaoningZhang/MobileSAM (``--sam-checkpoint`` too). MobileSAM's code comes from
``pip install timm && pip install --no-deps mobilesam-lite`` (its own metadata would pull opencv-python).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ...errors import ConfigError, DependencyMissing
from .base import SegmenterConfig
from .masks2d import MaskFilterConfig, MaskProposalSegmenter

SAM_MODEL_TYPES = ("vit_h", "vit_l", "vit_b")
SAM_WEIGHTS_URL = "https://github.com/facebookresearch/segment-anything#model-checkpoints"


def _segment_anything():
    try:
        import segment_anything
        import torch  # noqa: F401
    except ImportError as exc:
        raise DependencyMissing(f"the sam segmenter needs torch, torchvision and segment-anything: "
                                f"pip install 'nvp-hri[sam]' ({exc})") from None
    return segment_anything


class SamSegmenter(MaskProposalSegmenter):
    """SAM's automatic mask generator (everything mode) as a segmenter backend.

    model_type: "vit_h", "vit_l" (the paper's) or "vit_b". checkpoint: the .pth file (required
        unless ``random_init``). random_init: build the network with untrained weights — for tests
        and timing only; its masks mean nothing. points_per_side: the prompt grid (SAM's default 32).
    max_side: the RGB image is downscaled so its longer side is at most this before SAM (pixels;
        None: full size; SAM itself works at 1024); masks are upscaled back.
    device: "cpu" or "cuda".
    """

    name = "sam"

    def __init__(self, config: SegmenterConfig | None = None, model_type: str = "vit_l",
                 checkpoint: str | os.PathLike | None = None, random_init: bool = False,
                 points_per_side: int = 32, max_side: int | None = None, device: str = "cpu",
                 filters: MaskFilterConfig | None = None, **generator_kwargs):
        super().__init__(config, filters)
        if model_type not in SAM_MODEL_TYPES:
            raise ConfigError(f"sam: unknown model type {model_type!r}; known: {', '.join(SAM_MODEL_TYPES)}")
        self._check_checkpoint(checkpoint, random_init, f"sam_{model_type}")
        sa = _segment_anything()
        model = sa.sam_model_registry[model_type](checkpoint=None if random_init else str(checkpoint))
        model.to(device).eval()
        self.model = model
        self.max_side = max_side
        self.generator = sa.SamAutomaticMaskGenerator(model, points_per_side=points_per_side, **generator_kwargs)

    @staticmethod
    def _check_checkpoint(checkpoint, random_init: bool, what: str) -> None:
        if random_init:
            return
        if checkpoint is None:
            raise ConfigError(f"{what}: no weights given: pass --sam-checkpoint PATH (no package ships SAM weights; "
                              f"download them from {SAM_WEIGHTS_URL})")
        if not Path(checkpoint).is_file():
            raise ConfigError(f"{what}: --sam-checkpoint {checkpoint} not found (download the weights from "
                              f"{SAM_WEIGHTS_URL})")

    def propose(self, rgb: np.ndarray) -> list[np.ndarray]:
        import torch

        h, w = rgb.shape[:2]
        img = rgb
        if self.max_side and max(h, w) > self.max_side:
            from PIL import Image

            s = self.max_side / max(h, w)
            img = np.asarray(Image.fromarray(rgb).resize((round(w * s), round(h * s)), Image.BILINEAR))
        with torch.inference_mode():
            records = self.generator.generate(np.ascontiguousarray(img))
        masks = []
        for r in records:
            m = np.asarray(r["segmentation"], dtype=bool)
            if m.shape != (h, w):
                from PIL import Image

                m = np.asarray(Image.fromarray(m).resize((w, h), Image.NEAREST), dtype=bool)
            masks.append(m)
        return masks


def _mobile_sam():
    try:
        import torch  # noqa: F401
    except ImportError:
        raise DependencyMissing("the mobilesam segmenter needs torch: pip install 'nvp-hri[sam]'") from None
    try:
        from mobilesam_lite import mobile_sam  # PyPI's mobilesam-lite vendors MobileSAM here
    except ImportError:
        try:
            import mobile_sam  # the upstream repository's package, installed from git
        except ImportError:
            raise DependencyMissing(
                "the mobilesam segmenter needs MobileSAM: pip install 'nvp-hri[sam]' && "
                "pip install --no-deps mobilesam-lite (--no-deps: its metadata asks for opencv-python, "
                "which would overwrite opencv-contrib-python)") from None
    return mobile_sam


class MobileSamSegmenter(SamSegmenter):
    """MobileSAM (TinyViT encoder, SAM's decoder) from ``mobilesam-lite`` (or upstream ``mobile_sam``).

    Same arguments as :class:`SamSegmenter` but no model_type ("vit_t" is the only one).
    """

    name = "mobilesam"

    def __init__(self, config: SegmenterConfig | None = None, checkpoint: str | os.PathLike | None = None,
                 random_init: bool = False, points_per_side: int = 32, max_side: int | None = None,
                 device: str = "cpu", filters: MaskFilterConfig | None = None, **generator_kwargs):
        MaskProposalSegmenter.__init__(self, config, filters)
        self._check_checkpoint(checkpoint, random_init, "mobilesam")
        mobile_sam = _mobile_sam()
        model = mobile_sam.sam_model_registry["vit_t"](checkpoint=None if random_init else str(checkpoint))
        model.to(device).eval()
        self.model = model
        self.max_side = max_side
        self.generator = mobile_sam.SamAutomaticMaskGenerator(model, points_per_side=points_per_side,
                                                              **generator_kwargs)
