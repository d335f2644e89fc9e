"""The loss of the paper's Eq. 3.

    L = mean over the batch of  K * P * ((x^ - x)^2 + (y^ - y)^2)  +  BCE(P^, P)

with x, y normalised to [0, 1] of the patch, K = H * W (576 for 24x24), and the
position term masked where P = 0 (a negative's position is "don't care"). P may be
soft (the hard generator fades confidence to 0 near the borders).

With ``robust_scale_px`` = s the position term is a Charbonnier (pseudo-Huber) penalty of the
squared pixel error e^2, 2 s^2 (sqrt(1 + e^2 / s^2) - 1): e^2 for errors well under s, 2 s |e|
far above it, so samples whose centre is beyond recovery (heavy blur, glare and noise at
once) cannot drown the fine gradient of the clean ones. ``robust_mask`` (B,) limits the penalty
to the samples it marks (a curriculum's augmented ones); the others keep the squared error, so a
clean marker placed a pixel off still costs its full square.

Position-only nets have no confidence: they train on positives only and the loss is
the position term averaged over the positives in the batch.
"""

from __future__ import annotations

import torch
from torch.nn import functional as F


def eq3_loss(logits: torch.Tensor, target_xy: torch.Tensor, target_p: torch.Tensor, area: int,
             linear_xy: bool = False, robust_scale_px: float | None = None,
             robust_mask: torch.Tensor | None = None) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Eq. 3 from the network's logits (B, 3) or (B, 2); returns (loss, parts).

    ``linear_xy``: the x, y outputs are used as they are (the ReLU position-only net),
    otherwise through a sigmoid. The BCE uses the confidence logit (numerically safe).
    parts: "pos" (mean masked position term), "bce", "sq_err_px" (sum over positives of
    squared per-axis error in pixels... for RMSE bookkeeping) and "n_pos". ``robust_scale_px``:
    None for the paper's squared error, else the Charbonnier scale in px (see above).
    ``robust_mask`` (B,) bool: where the Charbonnier applies (None: every sample).
    """
    xy = logits[:, :2] if linear_xy else torch.sigmoid(logits[:, :2])
    sq = ((xy - target_xy) ** 2).sum(dim=1)
    pos_term = area * target_p * sq
    if robust_scale_px is not None:
        robust = target_p * charbonnier(area * sq, robust_scale_px)
        pos_term = robust if robust_mask is None else torch.where(robust_mask, robust, pos_term)
    n_pos = (target_p > 0).sum()
    parts: dict[str, torch.Tensor] = {"n_pos": n_pos.detach()}
    if logits.shape[1] >= 3:
        bce = F.binary_cross_entropy_with_logits(logits[:, 2], target_p, reduction="mean")
        pos = pos_term.mean()
        loss = pos + bce
        parts["bce"] = bce.detach()
    else:  # position-only: the position term on positives only
        pos = pos_term.sum() / n_pos.clamp(min=1)
        loss = pos
        parts["bce"] = torch.zeros(())
    parts["pos"] = pos.detach()
    side = float(area) ** 0.5  # square patches: normalised units -> px
    parts["sq_err_px"] = ((sq * (target_p > 0)).sum() * side * side).detach()
    return loss, parts


def heatmap_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Per-image sum of squared heatmap error, averaged over the batch."""
    return ((pred - target) ** 2).flatten(1).sum(dim=1).mean()


def charbonnier(sq_px: torch.Tensor, scale_px: float) -> torch.Tensor:
    """2 s^2 (sqrt(1 + e^2 / s^2) - 1) of squared pixel errors ``sq_px`` (B,): e^2 near 0, 2 s |e| far out."""
    s2 = float(scale_px) ** 2
    return 2.0 * s2 * (torch.sqrt(1.0 + sq_px / s2) - 1.0)
