"""Metrics of motion clips: physical plausibility (Penetrate, Float, Skate, PFC, jitter, bone-length
std) and MPJPE. Definitions: :mod:`morph_warp.metrics.physical`."""

from morph_warp.metrics.physical import (
    bone_length_std_mm,
    clip_metrics,
    contact_metrics,
    jitter,
    metric_device,
    motion_metrics,
    mpjpe_mm,
    pfc_score,
)

__all__ = [
    "bone_length_std_mm",
    "clip_metrics",
    "contact_metrics",
    "jitter",
    "metric_device",
    "motion_metrics",
    "mpjpe_mm",
    "pfc_score",
]
