"""Evaluation on labelled video: frame-level metrics and dataset loaders.

``metrics`` holds the ROC-based scores (micro/macro AUC, EER, partial AUC) and the
thesis's block confusion matrices; ``datasets`` turns dataset folders (UMN, UCSD,
a generic CSV) into :class:`Sequence` records without decoding any video.
"""

# A ``runner`` module (the engine behind ``flowportrait evaluate``: detect on every
# sequence, flow cache, metrics.json, plots) will be added here later.

from .datasets import (
    DATASETS,
    LABEL_CONVENTIONS,
    UMN_CAPTION_MASK,
    Sequence,
    get_dataset,
    load_csv,
    load_ucsd,
    load_umn,
)
from .metrics import (
    BLOCK_RULES,
    MacroAUC,
    auc,
    block_predictions,
    confusion_matrix,
    eer,
    macro_auc,
    micro_auc,
    partial_auc,
    roc_curve,
)

__all__ = [
    "roc_curve",
    "auc",
    "eer",
    "partial_auc",
    "micro_auc",
    "macro_auc",
    "MacroAUC",
    "block_predictions",
    "confusion_matrix",
    "BLOCK_RULES",
    "Sequence",
    "load_umn",
    "load_ucsd",
    "load_csv",
    "get_dataset",
    "DATASETS",
    "LABEL_CONVENTIONS",
    "UMN_CAPTION_MASK",
]
