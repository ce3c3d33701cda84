"""Evaluation of change masks written by ``ns-plenoci-diff`` (see :mod:`plenoci_ns.eval.metrics`)."""

from plenoci_ns.eval.metrics import (
    CONVENTIONS,
    HEADLINE_CONVENTION,
    Counts,
    EvalError,
    aggregate_scenes,
    binary_counts,
    classification_confusion,
    classification_metrics,
    evaluate,
    evaluate_scene,
    image_metrics,
    pooled_metrics,
    resize_nearest,
)

__all__ = [
    "CONVENTIONS",
    "HEADLINE_CONVENTION",
    "Counts",
    "EvalError",
    "aggregate_scenes",
    "binary_counts",
    "classification_confusion",
    "classification_metrics",
    "evaluate",
    "evaluate_scene",
    "image_metrics",
    "pooled_metrics",
    "resize_nearest",
]
