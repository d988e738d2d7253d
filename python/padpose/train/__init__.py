"""The learning phase: YOLO-txt data sets, augmentation, a small PyTorch detector, ONNX export and
the paper's Table 2 evaluation.

``padpose.train.dataset`` and ``padpose.train.evaluate`` need only numpy; ``model``, ``augment`` and
``loop`` need PyTorch (``pip install padpose[train]``, or ``pip install torch onnx``).
"""
from __future__ import annotations

#: The kinds of distractor ``mining.distractor_patch`` draws (here, where ``padpose train``'s arguments can read
#: them without importing torch).
DISTRACTOR_KINDS = ("blank", "ring", "holed_disk", "glyph", "ring_glyph", "polygon_glyph", "checker", "stripes", "text")


def require_torch():
    """Imports torch and onnx, or raises ImportError naming the install line."""
    try:
        import onnx  # noqa: F401
        import torch
    except ImportError as exc:
        raise ImportError(f"padpose train needs PyTorch and onnx ({exc}): pip install 'padpose[train]' "
                          "or pip install torch onnx") from exc
    return torch
