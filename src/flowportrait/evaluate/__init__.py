"""Evaluation on labelled video: frame-level metrics and dataset loaders.

``metrics`` holds the ROC-based scores (micro/macro AUC, EER, partial AUC) and the
thesis's block confusion matrices; ``datasets`` turns dataset folders (UMN, UCSD,
a generic CSV) into :class:`Sequence` records without decoding any video.
``runner`` is the engine behind ``flowportrait evaluate`` (detect on every
sequence, metrics.json, plots) and ``cache`` its on-disk cache of masked
orientation fields. They import the detector lazily, so loading the dataset
and metrics modules stays cheap.
"""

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
from .cache import FieldCache, cache_key, default_cache_dir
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
from .runner import EvaluationResult, SequenceResult, compute_metrics, evaluate, format_table

__all__ = [
    "evaluate",
    "EvaluationResult",
    "SequenceResult",
    "compute_metrics",
    "format_table",
    "FieldCache",
    "cache_key",
    "default_cache_dir",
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
