"""Measures of a motion: dynamics residual, contact drift, ZMP and support polygon (eq. 11)."""

from .metrics import dynamics_metrics, dynamics_residuals, support_margins

__all__ = ["dynamics_metrics", "dynamics_residuals", "support_margins"]
